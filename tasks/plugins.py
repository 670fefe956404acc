"""Plugins: every registry of the harness (methods, task families, data sources, executors) is an
entry-point group, and the harness declares its own entries in its pyproject.toml exactly as a plugin
package declares its own:

    [project.entry-points."ccil_bench.methods"]
    dart = "my_package.dart:METHOD"

Entry points live in the installed packages' metadata, so every process (the driver, a spawned pool
worker, a Ray worker) finds the same entries by name, with no registration code that must run first.
An entry is imported on first use (`Registry[name]`), once per process; one that fails to import, gives
the wrong kind of object or names itself otherwise raises `PluginError`, one line naming the entry point.
"""

from __future__ import annotations

import functools
import importlib.metadata
from collections.abc import Callable, Iterator, Mapping
from typing import Any, Generic, TypeVar

from tasks.errors import InputError

T = TypeVar("T")

DISTRIBUTION = "ccil-bench"  # the harness's own package: its entries are the shipped ones
GROUP_PREFIX = "ccil_bench."


class PluginError(InputError):
    """An installed entry point that cannot be used (it does not import, or gives the wrong object)."""


class Registry(Mapping[str, T], Generic[T]):
    """The entries of one entry-point group, by name, in `order` (default: the shipped ones first, then
    by name), each loaded on first use and checked by `check(name, obj) -> problem or ""`."""

    def __init__(self, group: str, what: str, check: Callable[[str, Any], str] | None = None,
                 order: Callable[[str, T], Any] | None = None):
        self.group = GROUP_PREFIX + group
        self.what = what  # "method", "task family", ...: for messages
        self._check = check
        self._order = order
        self._loaded: dict[str, T] = {}

    # --- the entries -------------------------------------------------------------------------------
    def entry_points(self) -> dict[str, importlib.metadata.EntryPoint]:
        """Name -> its entry point, shipped ones first, then by name (metadata order is alphabetical)."""
        return _group(self.group)

    def shipped(self) -> list[str]:
        """The names the harness itself declares (not a plugin's)."""
        return [n for n, ep in self.entry_points().items() if _dist(ep) == DISTRIBUTION]

    def describe(self, name: str) -> str:
        ep = self.entry_points()[name]
        return f"entry point {name} = {ep.value} (group {self.group}, package {_dist(ep) or '?'})"

    def load(self, name: str) -> T:
        if name in self._loaded:
            return self._loaded[name]
        eps = self.entry_points()
        if name not in eps:
            raise InputError(f"unknown {self.what} {name!r}; known: {', '.join(self) or 'none'} "
                             f"(plugins add more: entry points of group {self.group})")
        try:
            obj = eps[name].load()
        except Exception as exc:  # a plugin's own bug or a missing dependency: say which entry point
            raise PluginError(f"{self.describe(name)} failed to load: {type(exc).__name__}: "
                              f"{str(exc).strip().splitlines()[0] if str(exc).strip() else ''}") from exc
        problem = self._check(name, obj) if self._check is not None else ""
        if problem:
            raise PluginError(f"{self.describe(name)}: {problem}")
        self._loaded[name] = obj
        return obj

    # --- Mapping -----------------------------------------------------------------------------------
    def __getitem__(self, name: str) -> T:
        if name not in self.entry_points():
            raise KeyError(name)
        return self.load(name)

    def __iter__(self) -> Iterator[str]:
        names = list(self.entry_points())
        if self._order is not None:
            names.sort(key=lambda n: self._order(n, self.load(n)))
        return iter(names)

    def __len__(self) -> int:
        return len(self.entry_points())

    def __contains__(self, name: object) -> bool:
        return name in self.entry_points()

    def __repr__(self) -> str:
        return f"Registry({self.group!r}: {', '.join(self.entry_points())})"


@functools.cache
def _group(group: str) -> dict[str, importlib.metadata.EntryPoint]:
    found: dict[str, importlib.metadata.EntryPoint] = {}
    for ep in importlib.metadata.entry_points(group=group):
        other = found.get(ep.name)
        if other is not None and other.value != ep.value:
            raise PluginError(f"entry point {ep.name} of group {group} is declared twice: {other.value} "
                              f"(package {_dist(other) or '?'}) and {ep.value} (package {_dist(ep) or '?'})")
        found[ep.name] = ep
    if not any(_dist(ep) == DISTRIBUTION for ep in found.values()):
        # The harness's own entries come from its installed metadata: a checkout on PYTHONPATH without an
        # install (or an install from before the entry points existed) has none.
        raise PluginError(f"entry-point group {group} has no entry of package {DISTRIBUTION}: the harness is "
                          f"not installed or its metadata is stale; run `pip install -e .` in the checkout")
    return dict(sorted(found.items(), key=lambda item: (_dist(item[1]) != DISTRIBUTION, item[0])))


def _dist(ep: importlib.metadata.EntryPoint) -> str:
    dist = getattr(ep, "dist", None)
    return dist.name if dist is not None else ""


def is_instance(kind: type) -> Callable[[str, Any], str]:
    """A check: the entry gives an instance of `kind` whose `.name` is the entry's name."""

    def check(name: str, obj: Any) -> str:
        if not isinstance(obj, kind):
            return f"gives a {type(obj).__name__}, not a {kind.__module__}.{kind.__qualname__}"
        if getattr(obj, "name", name) != name:
            return f"gives a {kind.__name__} named {obj.name!r}; the entry point's name must be the same"
        return ""

    return check


def is_subclass(kind: type) -> Callable[[str, Any], str]:
    """A check: the entry gives a subclass of `kind`."""

    def check(name: str, obj: Any) -> str:
        if not (isinstance(obj, type) and issubclass(obj, kind)):
            return f"gives {obj!r}, not a subclass of {kind.__module__}.{kind.__qualname__}"
        return ""

    return check
