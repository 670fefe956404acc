"""The evaluation protocol: a task's fixed evaluation plan (`spec.eval_plan(eval_seed)`), all trials
stepped together.

Each trial of the plan has its reset seed and reset options (the chopsticks: 16 initial conditions x
3 trials, seeds from (task, ic, trial, eval_seed); a gym env: a fixed list of reset seeds). The policy is
reset once for all trials with a seed derived from (task, eval_seed) and sees env id = the trial's index
in the plan. Same policy, task and seed: the same outcomes. A trial row records `steps`, `success` where
the env reports it, and `return` for tasks scored by return.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tasks.family import TaskSpec, TrialSpec
from tasks.policy import Policy
from tasks.registry import get_task
from tasks.rollout import run_episodes
from tasks.seeding import derive_seed


@dataclass(frozen=True)
class Trial:
    ic: int
    trial: int
    success: bool | None  # None: the env does not report success
    steps: int
    ret: float | None = None  # the episode return, for tasks scored by return

    def row(self) -> dict[str, Any]:
        """The trial's row (JSON, CSV): ic, trial, success, steps, return; fields that do not apply left out."""
        row = {"ic": self.ic, "trial": self.trial, "success": self.success, "steps": self.steps,
               "return": self.ret}
        return {k: v for k, v in row.items() if v is not None}


@dataclass(frozen=True)
class Evaluation:
    task: str
    task_version: int
    seed: int
    trials: tuple[Trial, ...]
    policy: str = ""
    score_kind: str = "success"

    @property
    def n_trials(self) -> int:
        return len(self.trials)

    @property
    def n_success(self) -> int:
        return sum(bool(t.success) for t in self.trials)

    @property
    def success_rate(self) -> float:
        return self.n_success / self.n_trials if self.trials else 0.0

    @property
    def returns(self) -> np.ndarray:
        """Episode returns in plan order (empty unless the task is scored by return)."""
        return np.array([t.ret for t in self.trials if t.ret is not None], dtype=np.float64)

    @property
    def per_ic(self) -> list[dict[str, int]]:
        ics = sorted({t.ic for t in self.trials})
        return [{"ic": ic, "n_success": sum(bool(t.success) for t in self.trials if t.ic == ic),
                 "n_trials": sum(1 for t in self.trials if t.ic == ic)} for ic in ics]

    def to_dict(self) -> dict:
        """The JSON object of `python -m benchmark evaluate --json`."""
        out = {"task": self.task, "task_version": self.task_version, "policy": self.policy,
               "seed": self.seed, "score_kind": self.score_kind, "n_trials": self.n_trials,
               "n_success": self.n_success, "success_rate": self.success_rate, "per_ic": self.per_ic,
               "trials": [t.row() for t in self.trials]}
        if self.score_kind == "return":
            out["mean_return"] = float(self.returns.mean()) if self.trials else 0.0
        return out


def policy_seed(task: str, eval_seed: int) -> int:
    return derive_seed("policy", task, eval_seed)


_ENVS: dict[str, list] = {}


def _environments(spec: TaskSpec, n: int) -> list:
    """The plan's environments of a task, reused across evaluations in this process (allocating a MuJoCo
    data costs about a millisecond each). Safe: a reset with a seed restores everything a trial depends
    on (tests/tasks/test_env.py::test_reset_does_not_depend_on_history, and repeated evaluations)."""
    envs = _ENVS.setdefault(spec.gym_id, [])
    envs.extend(spec.make_env() for _ in range(n - len(envs)))
    return envs[:n]


def _run(spec: TaskSpec, policy: Policy, plan: Sequence[TrialSpec], eval_seed: int, **kwargs: Any) -> list:
    return run_episodes(spec, policy, [t.reset_seed for t in plan], [dict(t.options or {}) or None for t in plan],
                        policy_seed(spec.name, eval_seed), **kwargs)


def evaluate(policy: Policy, task: str, eval_seed: int, policy_name: str = "") -> Evaluation:
    """Run every trial of the task's evaluation plan under `policy`."""
    spec = get_task(task)
    plan = spec.eval_plan(eval_seed)
    episodes = _run(spec, policy, plan, eval_seed, envs=_environments(spec, len(plan)))
    by_return = spec.score_kind == "return"
    trials = tuple(Trial(t.ic, t.trial, e.success, e.steps, e.ret if by_return else None)
                   for t, e in zip(plan, episodes, strict=True))
    return Evaluation(spec.name, spec.version, int(eval_seed), trials, policy_name, spec.score_kind)


def video_trials(task: str, eval_seed: int, num: int) -> list[tuple[int, int]]:
    """`num` trials for a video: trial 0 of initial conditions spread over the plan's."""
    ics = sorted({t.ic for t in get_task(task).eval_plan(eval_seed)})
    return sorted({(ics[i * len(ics) // num], 0) for i in range(num)})


def record_rollout(policy: Policy, task: str, eval_seed: int, trials: Sequence[tuple[int, int]],
                   path: str | Path, **render_kwargs: Any) -> Path:
    """Re-run the given (ic, trial) trials of `evaluate` exactly, rendering them one after another into a
    video file (mp4 by ffmpeg). `render_kwargs` go to the family's env (chopsticks: width, height, camera)."""
    import imageio.v2 as imageio

    spec = get_task(task)
    plan = spec.eval_plan(eval_seed)
    keys = [(t.ic, t.trial) for t in plan]
    path = Path(path)
    with imageio.get_writer(path, fps=spec.control_hz, macro_block_size=8) as writer:
        for key in trials:
            index = keys.index(tuple(key))
            env = spec.make_env(render_mode="rgb_array", **render_kwargs)
            try:
                (episode,) = _run(spec, policy, [plan[index]], eval_seed, envs=[env], env_ids=[index],
                                  num_envs=len(plan), render=True)
            finally:
                env.close()
            for frame in episode.frames:
                writer.append_data(np.asarray(frame))
    return path
