"""The evaluation protocol: a task's fixed evaluation plan (`spec.eval_plan(eval_seed)`), stepped in
batches (`spec.env_batch` trials each; default all of them), the batches spread over processes.

Each trial of the plan has its reset seed and reset options (the chopsticks: 16 initial conditions x
3 trials, seeds from (task, ic, trial, eval_seed); a gym env: a fixed list of reset seeds). The policy is
reset for each batch with a seed derived from (task, eval_seed) and sees env id = the trial's index
in the plan (num_envs = the plan's length). Same policy, task and seed: the same outcomes, whatever the
number of processes (a batch always steps the same trials together). A trial row records `steps`, `success` where
the env reports it, and `return` for tasks scored by return.

Episodes (`episodes`, a study's `eval_episodes`, `evaluate --episodes`): the length of a plan that is a list
of episodes (a spec with `eval_episodes`, the gym family; default that number); a fixed plan takes none.

Evaluation noise (`noise`, a study's `[protocol] eval_noise` / `eval_noise_size`; default none): the env of
every trial wrapped by `tasks.eval_noise` (`mix`: observations and actions mixed with samples of their
spaces, the CCIL reference's evaluation), seeded per trial from its reset seed.
"""

from __future__ import annotations

import atexit
import concurrent.futures as cf
import multiprocessing as mp
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tasks.errors import InputError
from tasks.eval_noise import check_eval_noise, with_eval_noise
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
    noise: tuple[str, float] = ("none", 0.0)  # the evaluation noise (kind, size)
    episodes: int | None = None  # the plan's length where it was chosen (None: the task's own plan)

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
               "seed": self.seed, "eval_noise": self.noise[0], "eval_noise_size": self.noise[1],
               "score_kind": self.score_kind, "n_trials": self.n_trials,
               "n_success": self.n_success, "success_rate": self.success_rate, "per_ic": self.per_ic,
               "trials": [t.row() for t in self.trials]}
        from benchmark.stats.scores import get_score_kind

        return out | get_score_kind(self.score_kind).evaluation_fields(self.returns)


MAX_EPISODES = 10_000


def check_episodes(spec: TaskSpec, episodes: int | None) -> int | None:
    """`episodes` for a task's plan, or InputError: an int in 1..MAX_EPISODES, for a spec whose plan is a list
    of episodes (`eval_episodes`); None (the task's own plan) always. The task's default length is None."""
    if episodes is None:
        return None
    default = getattr(spec, "eval_episodes", None)
    if default is None:
        raise InputError(f"episodes {episodes}: task {spec.name!r} has a fixed evaluation plan "
                         f"({len(spec.eval_plan(0))} trials); a number of episodes applies to tasks whose plan is "
                         "a list of episodes (the gym family)")
    if isinstance(episodes, bool) or not isinstance(episodes, int) or not 1 <= episodes <= MAX_EPISODES:
        raise InputError(f"episodes {episodes!r}: allowed an int in 1..{MAX_EPISODES} (task {spec.name!r}: "
                         f"default {default})")
    return None if episodes == default else episodes


def simulator_problem(mujoco: str) -> str:
    """Why a cell evaluated in MuJoCo `mujoco` (a study's experiment `mujoco`; "": the project's own, the range
    this package requires) cannot run in this environment, or "" if it can."""
    from importlib.metadata import PackageNotFoundError, requires, version

    from packaging.requirements import Requirement

    installed = version("mujoco")
    if mujoco:
        return "" if installed == mujoco else (f"its agents are evaluated in mujoco {mujoco}, this environment has "
                                               f"{installed} (run it where {mujoco} is installed, e.g. tox -e mujoco2)")
    try:
        wanted = [Requirement(r) for r in requires("ccil-bench") or () if Requirement(r).name == "mujoco"]
    except PackageNotFoundError:  # a checkout without an install: nothing to compare with
        return ""
    if wanted and installed not in wanted[0].specifier:
        return (f"this environment has mujoco {installed}, not the project's ({wanted[0].specifier}): only an "
                "experiment that names its mujoco runs here")
    return ""


def eval_plan(spec: TaskSpec, eval_seed: int, episodes: int | None = None) -> tuple[TrialSpec, ...]:
    """The task's evaluation plan, of `episodes` episodes where given (see `check_episodes`)."""
    episodes = check_episodes(spec, episodes)
    return spec.eval_plan(eval_seed) if episodes is None else spec.eval_plan(eval_seed, episodes=episodes)


def policy_seed(task: str, eval_seed: int) -> int:
    return derive_seed("policy", task, eval_seed)


_ENVS: dict[tuple[str, str, float], list] = {}
NO_NOISE = ("none", 0.0)


def _environments(spec: TaskSpec, n: int, noise: tuple[str, float] = NO_NOISE) -> list:
    """The plan's environments of a task, reused across evaluations in this process (allocating a MuJoCo
    data costs about a millisecond each). Safe: a reset with a seed restores everything a trial depends
    on (tests/tasks/test_env.py::test_reset_does_not_depend_on_history, and repeated evaluations)."""
    envs = _ENVS.setdefault((spec.gym_id, *noise), [])
    envs.extend(with_eval_noise(spec.make_env(), *noise) for _ in range(n - len(envs)))
    return envs[:n]


def _run(spec: TaskSpec, policy: Policy, plan: Sequence[TrialSpec], eval_seed: int, **kwargs: Any) -> list:
    return run_episodes(spec, policy, [t.reset_seed for t in plan], [dict(t.options or {}) or None for t in plan],
                        policy_seed(spec.name, eval_seed), **kwargs)


def batches(spec: TaskSpec, plan: Sequence[TrialSpec]) -> list[list[int]]:
    """The plan's trials (indices) in the batches stepped together: `spec.env_batch` consecutive trials
    each (default: the whole plan in one batch). A batch is the unit of work, whatever the number of
    processes: the policy sees the same rows at every step, so the trial rows do not depend on it."""
    size = getattr(spec, "env_batch", None) or len(plan)
    return [list(range(i, min(i + size, len(plan)))) for i in range(0, len(plan), size)]


def granted_cores() -> int:
    """The cores this process may use: the runner's share for a cell (its workers' OMP_NUM_THREADS, set
    by LocalPool and by Ray), else the CPUs this process may run on."""
    value = os.environ.get("OMP_NUM_THREADS", "")
    if value.isdigit() and int(value) > 0:
        return int(value)
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def eval_processes(spec: TaskSpec, processes: int | None = None) -> int:
    """Processes for one evaluation: `processes` if given, else the spec's `eval_processes` (default 1:
    a batched MuJoCo plan is fastest in one process) capped by the granted cores; never more than the
    plan has batches."""
    n = processes if processes is not None else min(getattr(spec, "eval_processes", 1), granted_cores())
    if n < 1:
        raise InputError(f"processes {n}: the number of evaluation processes must be at least 1")
    return min(n, len(batches(spec, spec.eval_plan(0))))


def _run_batches(task: str, policy: Policy, eval_seed: int, work: Sequence[Sequence[int]],
                 noise: tuple[str, float] = NO_NOISE, episodes: int | None = None) -> list[tuple[int, Any]]:
    """Run the given batches of the plan (in this process or a worker): (plan index, episode) pairs."""
    spec = get_task(task)
    plan = eval_plan(spec, eval_seed, episodes)
    envs = _environments(spec, max(len(b) for b in work), noise)
    out = []
    for batch in work:
        episodes = _run(spec, policy, [plan[i] for i in batch], eval_seed, envs=envs[:len(batch)], env_ids=batch,
                        num_envs=len(plan))
        out.extend(zip(batch, episodes, strict=True))
    return out


_POOLS: dict[int, cf.ProcessPoolExecutor] = {}


def _pool(processes: int) -> cf.ProcessPoolExecutor:
    """A persistent pool of spawned evaluation workers (their environments stay built between
    evaluations), one torch thread each."""
    if processes not in _POOLS:
        _POOLS[processes] = cf.ProcessPoolExecutor(processes, mp_context=mp.get_context("spawn"),
                                                   initializer=_init_worker, initargs=(os.getpid(),))
    return _POOLS[processes]


def _init_worker(parent_pid: int) -> None:
    from benchmark.execution.executor import die_with_parent

    die_with_parent(parent_pid)  # a runner's worker killed mid-evaluation takes its evaluation processes along
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[var] = "1"
    os.environ.setdefault("MUJOCO_GL", "osmesa")
    os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])


@atexit.register
def _close_pools() -> None:
    for pool in _POOLS.values():
        pool.shutdown(wait=True, cancel_futures=True)
    _POOLS.clear()


def evaluate(policy: Policy, task: str, eval_seed: int, policy_name: str = "",
             processes: int | None = None, noise: tuple[str, float] = NO_NOISE,
             episodes: int | None = None) -> Evaluation:
    """Run every trial of the task's evaluation plan under `policy`, its batches spread over
    `eval_processes(spec, processes)` processes (the policy is pickled to the workers); the trial rows
    are the same for any number of processes. `noise`: (kind, size) of the evaluation noise; `episodes`:
    the plan's length, for a task whose plan is a list of episodes (`check_episodes`)."""
    noise = (str(noise[0]), float(noise[1]))
    check_eval_noise(*noise)
    spec = get_task(task)
    episodes = check_episodes(spec, episodes)
    plan = eval_plan(spec, eval_seed, episodes)
    work = batches(spec, plan)
    n = eval_processes(spec, processes)
    if n == 1:
        results = _run_batches(spec.name, policy, eval_seed, work, noise, episodes)
    else:
        pool = _pool(n)
        # One future per batch: a process that finishes its batch early takes the next (trials differ in
        # length: failures run to the time limit), instead of a fixed share that one slow batch holds up.
        futures = [pool.submit(_run_batches, spec.name, policy, eval_seed, [batch], noise, episodes)
                   for batch in work]
        results = [pair for future in futures for pair in future.result()]
    ran = [episode for _, episode in sorted(results, key=lambda pair: pair[0])]
    from benchmark.stats.scores import get_score_kind

    kind = get_score_kind(spec.score_kind)
    trials = tuple(Trial(t.ic, t.trial, e.success, e.steps, kind.trial_return(e.ret))
                   for t, e in zip(plan, ran, strict=True))
    return Evaluation(spec.name, spec.version, int(eval_seed), trials, policy_name, spec.score_kind, noise, episodes)


def plan_shape(spec: TaskSpec) -> tuple[int, int]:
    """(initial conditions, trials per initial condition) of the task's plan (chopsticks: 16, 3)."""
    plan = spec.eval_plan(0)
    n_ics, n_trials = len({t.ic for t in plan}), max(t.trial for t in plan) + 1
    if len(plan) != n_ics * n_trials:
        raise InputError(f"task {spec.name}: its plan is not initial conditions x trials ({len(plan)} trials)")
    return n_ics, n_trials


def evaluate_slots(policy: Policy, task: str, eval_seed: int, slots: Sequence[tuple[int, int]],
                   noise: tuple[str, float] = NO_NOISE) -> list[Trial]:
    """The given (initial condition, trial) slots of the plan, in the order given (a sequential comparison's
    next pairs): each plan's slots stepped together as one batch, the policy seeing the slot's plan index as
    its env id. A trial index k past the plan's n repetitions is trial k % n of the plan for eval_seed + k // n
    (another draw of that initial condition's noise, from the family's own seeding)."""
    spec = get_task(task)
    noise = (str(noise[0]), float(noise[1]))
    check_eval_noise(*noise)
    from benchmark.stats.scores import get_score_kind

    _, n_trials = plan_shape(spec)
    kind = get_score_kind(spec.score_kind)
    by_seed: dict[int, list[int]] = {}
    for i, (_, trial) in enumerate(slots):
        by_seed.setdefault(eval_seed + trial // n_trials, []).append(i)
    out: list[Trial | None] = [None] * len(slots)
    for seed, members in by_seed.items():
        plan = spec.eval_plan(seed)
        index = {(t.ic, t.trial): i for i, t in enumerate(plan)}
        keys = [(slots[i][0], slots[i][1] % n_trials) for i in members]
        missing = [k for k in keys if k not in index]
        if missing:
            raise InputError(f"task {spec.name}: no initial condition {missing[0][0]} in its plan")
        rows = [index[k] for k in keys]
        envs = _environments(spec, len(rows), noise)
        episodes = _run(spec, policy, [plan[r] for r in rows], seed, envs=envs, env_ids=rows, num_envs=len(plan))
        for i, e in zip(members, episodes, strict=True):
            out[i] = Trial(slots[i][0], slots[i][1], e.success, e.steps, kind.trial_return(e.ret))
    return [t for t in out if t is not None]


def video_trials(task: str, eval_seed: int, num: int, episodes: int | None = None) -> list[tuple[int, int]]:
    """`num` trials for a video: trial 0 of initial conditions spread over the plan's."""
    ics = sorted({t.ic for t in eval_plan(get_task(task), eval_seed, episodes)})
    return sorted({(ics[i * len(ics) // num], 0) for i in range(num)})


def record_rollout(policy: Policy, task: str, eval_seed: int, trials: Sequence[tuple[int, int]],
                   path: str | Path, noise: tuple[str, float] = NO_NOISE, episodes: int | None = None,
                   **render_kwargs: Any) -> Path:
    """Re-run the given (ic, trial) trials of `evaluate` exactly, rendering them one after another into a
    video file (mp4 by ffmpeg). `render_kwargs` go to the family's env (chopsticks: width, height, camera)."""
    import imageio.v2 as imageio

    spec = get_task(task)
    plan = eval_plan(spec, eval_seed, episodes)
    keys = [(t.ic, t.trial) for t in plan]
    path = Path(path)
    with imageio.get_writer(path, fps=spec.control_hz, macro_block_size=8) as writer:
        for key in trials:
            index = keys.index(tuple(key))
            env = with_eval_noise(spec.make_env(render_mode="rgb_array", **render_kwargs), *noise)
            try:
                (episode,) = _run(spec, policy, [plan[index]], eval_seed, envs=[env], env_ids=[index],
                                  num_envs=len(plan), render=True)
            finally:
                env.close()
            for frame in episode.frames:
                writer.append_data(np.asarray(frame))
    return path
