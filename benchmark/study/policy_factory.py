"""A policy from elsewhere: `module:factory`, where `factory(task)` (or, given a file, `factory(task, path)`)
returns an object with the Policy interface (`tasks.policy.Policy`: `reset(num_envs, seed)`, `act(obs,
env_ids)`), e.g. a robomimic or LeRobot checkpoint behind a small adapter, or one's own torch module.

It is evaluated on the protocol like any policy, and recorded with what identifies it: the module, the
factory, the module's file and its SHA-256, the installed package that holds it (and its version), and
the file it was given with its SHA-256, and the policy's own `version` attribute if it has one (a
checkpoint's hash, a release name: whatever the factory reports).
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.metadata
import re
from pathlib import Path
from typing import Any

from tasks.errors import InputError
from tasks.family import TaskSpec
from tasks.policy import Policy

_SPEC = re.compile(r"^[A-Za-z_][\w.]*:[A-Za-z_]\w*$")


def is_factory(text: str) -> bool:
    """Whether `text` names a factory (`package.module:function`) rather than a file."""
    return bool(_SPEC.match(text)) and not Path(text).exists()


def factory(spec: str, *, what: str = "--policy") -> tuple[Any, Any]:
    """The module and the function `spec` names, imported and checked (a study checks its factories so before
    any work starts); InputError naming `what` otherwise."""
    if not _SPEC.match(spec):
        raise InputError(f"{what} {spec}: not a factory; expected module:function (e.g. my_pkg.policies:make)")
    module_name, factory_name = spec.split(":")
    try:
        module = importlib.import_module(module_name)
    except Exception as exc:  # the user's module: whatever it raises is bad input here
        raise InputError(f"{what} {spec}: module {module_name} does not import ({type(exc).__name__}: "
                         f"{_first_line(exc)})") from None
    function = getattr(module, factory_name, None)
    if not callable(function):
        raise InputError(f"{what} {spec}: module {module_name} has no function {factory_name!r}")
    return module, function


def load(spec: str, task: TaskSpec, file: str | Path | None = None, *, what: str = "--policy") -> tuple[Policy, dict]:
    """The policy `spec` makes for `task` (given `file`, if any), and its identity (JSON-able)."""
    module, make = factory(spec, what=what)
    path = None if file is None else Path(file)
    if path is not None and not path.is_file():
        raise InputError(f"{what}-file {path}: no such file")
    try:
        policy = make(task) if path is None else make(task, path)
    except InputError:
        raise
    except Exception as exc:
        raise InputError(f"{what} {spec}: the factory failed for task {task.name} ({type(exc).__name__}: "
                         f"{_first_line(exc)})") from None
    if not isinstance(policy, Policy):
        raise InputError(f"{what} {spec}: the factory returned a {type(policy).__name__}, which has no "
                         f"reset(num_envs, seed) and act(observations, env_ids) (tasks.policy.Policy)")
    reported = getattr(policy, "version", None)  # what the policy says it is (a checkpoint's hash, a release)
    return policy, {**identity(spec, module, path), "policy_version": None if reported is None else str(reported)}


def identity(spec: str, module: Any, path: Path | None) -> dict[str, Any]:
    """What identifies a factory's policy in a record."""
    module_file = getattr(module, "__file__", None)
    package, version = _distribution(module.__name__)
    return {"name": spec, "module": module.__name__, "factory": spec.split(":")[1],
            "module_file": module_file, "module_sha256": _sha256(Path(module_file)) if module_file else None,
            "package": package, "package_version": version,
            "path": None if path is None else str(path.resolve()),
            "sha256": None if path is None else _sha256(path)}


def _distribution(module: str) -> tuple[str | None, str | None]:
    top = module.split(".")[0]
    for dist in importlib.metadata.packages_distributions().get(top, []):
        try:
            return dist, importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            continue
    return None, None


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else ""
