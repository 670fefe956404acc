"""Methods by name: a study file says `bc`, `noise_bc`, `ccil`, or a plugin's method.

The entry-point group `ccil_bench.methods` (tasks.plugins): name -> a `baselines.method.Method`. The
harness's three are declared in its pyproject.toml; a plugin package declares its own the same way.
Names are listed in the methods' `order` (BC first: the usual reference), then by name.
"""

from __future__ import annotations

from baselines.method import Method
from tasks.errors import InputError
from tasks.plugins import Registry, is_instance

METHODS: Registry[Method] = Registry("methods", "method", check=is_instance(Method),
                                     order=lambda name, method: (method.order, name))


def method_names() -> list[str]:
    return list(METHODS)


def shipped_method_names() -> list[str]:
    """The harness's own methods (what the golden record covers), in the registry's order."""
    shipped = set(METHODS.shipped())
    return [name for name in METHODS if name in shipped]


def get_method(name: str) -> Method:
    if name not in METHODS:
        raise InputError(f"unknown method {name!r}; known methods: {method_names()}")
    return METHODS[name]
