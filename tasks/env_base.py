"""What every family's gymnasium environment shares (in the spirit of robomimic's `EnvBase`).

A family's env (`tasks.chopsticks.env.ChopstickEnv`, `tasks.robosuite.env.RobosuiteEnv`) subclasses `EnvBase`
and keeps in its own file what its simulator does differently: building the scene, starting an episode at a
placement, applying an action, the success predicate, the observation, rendering and `state()`. Here: the
task and render-mode arguments, the reset options (`{"initial_condition": k}`, `{"placement": array}`, or
a demo placement drawn away from every initial condition), the action check, and the episode bookkeeping
(steps, actuation noise, time limit, reward, info).
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium
import numpy as np

RENDER_MODES = (None, "rgb_array")


class EnvBase(gymnasium.Env):
    """Base of a family's env. Subclasses implement `_start_episode`, `_apply_action`, `_is_success` and
    `_observe`; the task (a family's spec) gives `initial_conditions`, `sample_demo_placement`, `noise`,
    `act_layout` and `max_steps`."""

    def __init__(self, task: Any, render_mode: str | None = None):
        if isinstance(task, str):
            from tasks.registry import get_task  # the registry imports the families, which import their envs

            task = get_task(task)
        if render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode {render_mode!r}: allowed None or 'rgb_array'")
        self.task = task
        self.render_mode = render_mode
        self._act_dim = task.act_layout.dim
        self._steps = 0
        self._actuation_error = np.zeros(7)
        self._placement = np.zeros(0)
        self._initial_condition = -1

    # ---- gymnasium API ------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        rng, task = self.np_random, self.task
        options = options or {}
        self._initial_condition = int(options.get("initial_condition", -1))
        if self._initial_condition >= 0:
            placement = task.initial_conditions[self._initial_condition]
        elif "placement" in options:
            placement = np.asarray(options["placement"], dtype=np.float64)
        else:
            placement = task.sample_demo_placement(rng)
        self._placement = np.array(placement, dtype=np.float64)
        # The family's draws (placement jitter, start pose) come before the actuation noise's: this order
        # is part of every recorded trial.
        self._start_episode(rng)
        self._actuation_error = task.noise.initial_actuation(rng)
        self._steps = 0
        return self._observe(), self._info(False)

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        # A 1-d array converts straight to floats: numpy's per-call overhead would rival a chopstick step.
        if isinstance(action, np.ndarray) and action.ndim == 1:
            a = action.tolist()
        else:
            a = np.asarray(action, dtype=np.float64).reshape(-1).tolist()
        if len(a) != self._act_dim or not all(map(math.isfinite, a)):
            raise ValueError(f"action must be {self._act_dim} finite floats, got {action!r}")
        self._apply_action(a)
        self._steps += 1
        success = self._is_success()
        truncated = not success and self._steps >= self.task.max_steps
        return self._observe(), float(success), success, truncated, self._info(success)

    # ---- what each family implements ---------------------------------------------------------------
    def _start_episode(self, rng: np.random.Generator) -> None:
        """Put the scene at `self._placement` (jitter and start pose drawn from rng), at rest."""
        raise NotImplementedError

    def _apply_action(self, a: list[float]) -> None:
        """Advance one control step towards target `a` (actuation noise included)."""
        raise NotImplementedError

    def _is_success(self) -> bool:
        """The task's success predicate on the true simulator state."""
        raise NotImplementedError

    def _observe(self) -> np.ndarray:
        """The float32 observation (`task.obs_layout`), sensor noise included."""
        raise NotImplementedError

    # ---- shared internals ----------------------------------------------------------------------------
    def _info(self, success: bool) -> dict[str, Any]:
        return {"success": success, "steps": self._steps, "initial_condition": self._initial_condition,
                "placement": self._placement.copy()}
