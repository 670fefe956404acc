"""What the task families whose placements are (x, y, heading) on a table share (chopsticks, robosuite):
their fixed initial conditions, demo placements drawn away from them, and the tasks' identity and layouts."""

from __future__ import annotations

from functools import cached_property
from typing import ClassVar

import numpy as np

from tasks.layout import Kind, Layout

# The standard parts (ARCHITECTURE.md, Layouts); a task appends its `extra_obs` to the observation's.
BASE_OBS: tuple[tuple[str, int, Kind], ...] = (
    ("ee_pos", 3, "position"), ("ee_quat", 4, "quaternion"), ("opening", 1, "opening"),
    ("object_pos", 3, "position"), ("object_quat", 4, "quaternion"))
ACTION: tuple[tuple[str, int, Kind], ...] = (
    ("target_pos", 3, "position"), ("target_quat", 4, "quaternion"), ("target_opening", 1, "opening"))


def grid_initial_conditions(xs: tuple[float, ...], ys: tuple[float, ...], yaw_span: float) -> np.ndarray:
    """16 placements (x, y, heading) on a 4 x 4 grid, headings spread over [-yaw_span, yaw_span] in a
    fixed shuffled order so that heading is not tied to the grid position."""
    order = (0, 11, 6, 13, 4, 9, 2, 15, 8, 3, 14, 5, 12, 7, 10, 1)
    cells = [(x, y) for y in ys for x in xs]
    yaws = np.linspace(-yaw_span, yaw_span, len(cells))
    return np.array([(x, y, yaws[order[k]]) for k, (x, y) in enumerate(cells)])


class PlacedTask:
    """Base of a table family's task base class (`tasks.chopsticks.task.Task`,
    `tasks.robosuite.task.RobosuiteTask`); the family's class gives `sample_placement`."""

    name: ClassVar[str]
    version: ClassVar[int]
    extra_obs: ClassVar[tuple[tuple[str, int, Kind], ...]] = ()  # task-specific observation parts
    # 16 fixed placements [16, placement_dim]; the protocol's initial conditions.
    initial_conditions: ClassVar[np.ndarray]
    # Demo placements closer than this (in the placement's x, y) to an initial condition are redrawn, so
    # that no demonstration starts at an evaluation condition.
    ic_exclusion_radius: ClassVar[float] = 0.004

    def sample_placement(self, rng: np.random.Generator) -> np.ndarray:
        """A nominal placement drawn from the task's workspace distribution (for demonstrations)."""
        raise NotImplementedError

    @property
    def gym_id(self) -> str:
        return f"ccil_bench/{self.name}-v{self.version}"

    @cached_property
    def obs_layout(self) -> Layout:
        return Layout.build(*BASE_OBS, *self.extra_obs)

    @cached_property
    def act_layout(self) -> Layout:
        return Layout.build(*ACTION)

    def near_initial_condition(self, placement: np.ndarray) -> bool:
        d = np.linalg.norm(self.initial_conditions[:, :2] - np.asarray(placement)[:2], axis=1)
        return bool(d.min() < self.ic_exclusion_radius)

    def sample_demo_placement(self, rng: np.random.Generator) -> np.ndarray:
        """A placement from the workspace distribution, away from every initial condition."""
        while True:
            placement = self.sample_placement(rng)
            if not self.near_initial_condition(placement):
                return placement
