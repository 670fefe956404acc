"""The evaluation protocol: 16 fixed initial conditions x 3 trials, stepped together.

Trial (ic, trial) starts at the task's initial condition `ic` with seed
`tasks.seeding.trial_seed(task, ic, trial, eval_seed)` (placement jitter, sensor and actuation noise);
the policy is reset once for the 48 trials with a seed derived from (task, eval_seed) and sees
env id `ic * 3 + trial` for that trial. Same policy, task and seed: the same 48 outcomes.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from tasks.policy import Policy
from tasks.registry import get_task
from tasks.rollout import run_episodes
from tasks.seeding import derive_seed, trial_seed

NUM_ICS = 16
TRIALS_PER_IC = 3


@dataclass(frozen=True)
class Trial:
    ic: int
    trial: int
    success: bool
    steps: int


@dataclass(frozen=True)
class Evaluation:
    task: str
    task_version: int
    seed: int
    trials: tuple[Trial, ...]
    policy: str = ""

    @property
    def n_trials(self) -> int:
        return len(self.trials)

    @property
    def n_success(self) -> int:
        return sum(t.success for t in self.trials)

    @property
    def success_rate(self) -> float:
        return self.n_success / self.n_trials if self.trials else 0.0

    @property
    def per_ic(self) -> list[dict[str, int]]:
        return [{"ic": ic, "n_success": sum(t.success for t in self.trials if t.ic == ic),
                 "n_trials": sum(1 for t in self.trials if t.ic == ic)} for ic in range(NUM_ICS)]

    def to_dict(self) -> dict:
        """The JSON object of `python -m benchmark evaluate --json`."""
        return {"task": self.task, "task_version": self.task_version, "policy": self.policy,
                "seed": self.seed, "n_trials": self.n_trials, "n_success": self.n_success,
                "success_rate": self.success_rate, "per_ic": self.per_ic,
                "trials": [asdict(t) for t in self.trials]}


def trial_keys() -> list[tuple[int, int]]:
    """(ic, trial) of the 48 trials, in env-id order."""
    return [(ic, trial) for ic in range(NUM_ICS) for trial in range(TRIALS_PER_IC)]


def policy_seed(task: str, eval_seed: int) -> int:
    return derive_seed("policy", task, eval_seed)


_ENVS: dict[str, list] = {}


def _environments(spec) -> list:
    """The 48 environments of a task, reused across evaluations in this process (allocating a MuJoCo
    data costs about a millisecond each). Safe: a reset with a seed restores everything a trial depends
    on (tests/tasks/test_env.py::test_reset_does_not_depend_on_history, and repeated evaluations)."""
    from tasks.env import ChopstickEnv

    if spec.gym_id not in _ENVS:
        _ENVS[spec.gym_id] = [ChopstickEnv(spec) for _ in range(NUM_ICS * TRIALS_PER_IC)]
    return _ENVS[spec.gym_id]


def evaluate(policy: Policy, task: str, eval_seed: int, policy_name: str = "") -> Evaluation:
    """Run the 48 trials of `task` under `policy`."""
    spec = get_task(task)
    keys = trial_keys()
    episodes = run_episodes(spec, policy, [trial_seed(spec.name, ic, t, eval_seed) for ic, t in keys],
                            [{"initial_condition": ic} for ic, _ in keys], policy_seed(spec.name, eval_seed),
                            envs=_environments(spec))
    trials = tuple(Trial(ic, t, e.success, e.steps) for (ic, t), e in zip(keys, episodes, strict=True))
    return Evaluation(spec.name, spec.version, int(eval_seed), trials, policy_name)


def record_rollout(policy: Policy, task: str, eval_seed: int, trials: Sequence[tuple[int, int]],
                   path: str | Path, width: int = 320, height: int = 240, camera: str = "front") -> Path:
    """Re-run the given (ic, trial) trials of `evaluate` exactly, rendering them one after another into a
    video file (mp4 by ffmpeg)."""
    import imageio.v2 as imageio

    from tasks.env import ChopstickEnv

    spec = get_task(task)
    keys = trial_keys()
    path = Path(path)
    with imageio.get_writer(path, fps=spec.control_hz, macro_block_size=8) as writer:
        for ic, t in trials:
            env = ChopstickEnv(spec, render_mode="rgb_array", width=width, height=height, camera=camera)
            try:
                (episode,) = run_episodes(spec, policy, [trial_seed(spec.name, ic, t, eval_seed)],
                                          [{"initial_condition": ic}], policy_seed(spec.name, eval_seed),
                                          envs=[env], env_ids=[keys.index((ic, t))], num_envs=len(keys),
                                          render=True)
            finally:
                env.close()
            for frame in episode.frames:
                writer.append_data(np.asarray(frame))
    return path
