"""The task registry: name -> task class (one line per task), gymnasium registration, experts."""

from __future__ import annotations

import gymnasium

from tasks.errors import InputError
from tasks.gear_insertion import GearInsertion
from tasks.grasp_coin import GraspCoin
from tasks.grasp_cube import GraspCube
from tasks.policy import Policy
from tasks.task import Task

TASKS: dict[str, type[Task]] = {
    "GraspCube": GraspCube,
    "GraspCoin": GraspCoin,
    "GearInsertion": GearInsertion,
}

_INSTANCES: dict[str, Task] = {}


def task_names() -> list[str]:
    return list(TASKS)


def get_task(name: str) -> Task:
    """The task spec (a `Task` instance): name, version, layouts, control_hz, max_steps,
    default_num_demos, initial_conditions."""
    if name not in TASKS:
        raise InputError(f"unknown task {name!r}; known tasks: {', '.join(TASKS)}")
    if name not in _INSTANCES:
        _INSTANCES[name] = TASKS[name]()
    return _INSTANCES[name]


def make_env(name: str, **kwargs) -> gymnasium.Env:
    """A new environment of the task (kwargs: render_mode, width, height, camera)."""
    from tasks.env import ChopstickEnv

    return ChopstickEnv(get_task(name), **kwargs)


def make_expert(name: str) -> Policy:
    return get_task(name).make_expert()


def register_gymnasium_envs() -> None:
    """Register every task as `ccil_bench/<Name>-v<version>` (idempotent)."""
    for name, cls in TASKS.items():
        env_id = f"ccil_bench/{name}-v{cls.version}"
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point="tasks.env:ChopstickEnv", kwargs={"task": name},
                               disable_env_checker=False)
