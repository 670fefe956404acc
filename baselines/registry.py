"""Methods by name: a study file says `bc`, `noise_bc` or `ccil`. A new method is one module plus one line."""

from __future__ import annotations

from baselines import bc, ccil, noise_bc
from baselines.method import Method
from tasks.errors import InputError

METHODS: dict[str, Method] = {m.name: m for m in (bc.METHOD, noise_bc.METHOD, ccil.METHOD)}


def method_names() -> list[str]:
    return list(METHODS)


def get_method(name: str) -> Method:
    try:
        return METHODS[name]
    except KeyError:
        raise InputError(f"unknown method {name!r}; known methods: {method_names()}") from None
