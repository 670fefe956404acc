"""The task registry: family name -> its `Family` (the entry-point group `ccil_bench.task_families`,
tasks.plugins; the harness's three are declared in its pyproject.toml, a plugin package adds its own).

Families are imported on first use, so importing `tasks` (or `tasks.datasets`) imports no family's code.
Importing this module registers every listed task with gymnasium (`gymnasium.make(spec.gym_id)`; in a
fresh process `gymnasium.make("tasks.registry:ccil_bench/GraspCube-v3")` imports it first), with
`max_episode_steps` set to the task's time limit; the entry points are "module:class" strings, so an env
made from its gymnasium spec needs no import first.
"""

from __future__ import annotations

from typing import Any

import gymnasium

from tasks.errors import InputError
from tasks.family import Family, TaskSpec
from tasks.plugins import Registry, is_instance
from tasks.policy import Policy

FAMILIES: Registry[Family] = Registry("task_families", "task family", check=is_instance(Family))

_INSTANCES: dict[str, TaskSpec] = {}


def family(name: str) -> Family:
    if name not in FAMILIES:
        raise InputError(f"unknown task family {name!r}; known families: {', '.join(FAMILIES)}")
    return FAMILIES[name]


def families() -> list[Family]:
    return [family(name) for name in FAMILIES]


def task_names() -> list[str]:
    """The listed tasks of every family (a family may resolve other names too, e.g. gym ids)."""
    return [name for fam in families() for name in fam.tasks]


def shipped_task_names() -> list[str]:
    """The listed tasks of the harness's own families (what the golden record covers)."""
    return [name for fam in map(family, FAMILIES.shipped()) for name in fam.tasks]


def known_tasks() -> str:
    """What a task name may be, for messages and `--help`: the listed tasks, and what families resolve
    besides (e.g. "or any installed gymnasium env id (gym)")."""
    others = [f"{fam.resolves} ({fam.name})" for fam in families() if fam.resolve is not None and fam.resolves]
    return ", ".join(task_names()) + (f"; or {'; or '.join(others)}" if others else "")


def get_task(name: str) -> TaskSpec:
    """The task's spec (see `tasks.family.TaskSpec`), made once per process."""
    spec = find_task(name)
    if spec is None:
        raise InputError(f"unknown task {name!r}; known tasks: {known_tasks()}")
    return spec


def find_task(name: str) -> TaskSpec | None:
    """The task's spec, or None when no family lists or resolves the name (InputError when one resolves
    it but cannot use it, e.g. a gymnasium id of an env with image observations)."""
    if name in _INSTANCES:
        return _INSTANCES[name]
    spec = None
    for fam in families():
        if name in fam.tasks:
            spec = fam.tasks[name]()
            break
    else:
        for fam in families():
            if fam.resolve is not None and (spec := fam.resolve(name)) is not None:
                break
    if spec is not None:
        _INSTANCES[name] = spec
    return spec


def make_env(name: str, **kwargs: Any) -> gymnasium.Env:
    """A new environment of the task (kwargs as the family's env takes, e.g. render_mode)."""
    return get_task(name).make_env(**kwargs)


def make_expert(name: str) -> Policy:
    return get_task(name).make_expert()


def register_gymnasium_envs() -> None:
    """Register every listed task of every family with an entry point (idempotent)."""
    for fam in families():
        if not fam.entry_point:
            continue
        for name in fam.tasks:
            spec = get_task(name)
            if spec.gym_id not in gymnasium.registry:
                gymnasium.register(id=spec.gym_id, entry_point=fam.entry_point, kwargs=fam.entry_kwargs(spec),
                                   max_episode_steps=spec.max_steps, disable_env_checker=False)


register_gymnasium_envs()
