"""The gym family: any installed gymnasium env id as a task, scored by return on a fixed plan of reset seeds."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest

from benchmark.study.protocol import evaluate
from tasks.errors import InputError
from tasks.registry import get_task, task_names

HOPPER = "Hopper-v5"


class Constant:
    """A policy that always sends one action (a real Policy: reset + act)."""

    def __init__(self, action: np.ndarray):
        self.action = np.asarray(action, dtype=np.float32)

    def reset(self, num_envs: int, seed: int | None = None) -> None:
        pass

    def act(self, observations: np.ndarray, env_ids: np.ndarray | None = None) -> np.ndarray:
        return np.tile(self.action, (len(observations), 1))


def test_hopper_spec() -> None:
    spec = get_task(HOPPER)
    assert HOPPER in task_names()
    assert (spec.family, spec.score_kind, spec.gym_id) == ("gym", "return", HOPPER)
    assert (spec.obs_layout.dim, spec.act_layout.dim, spec.max_steps, spec.control_hz) == (11, 3, 1000, 125)
    assert spec.reference_returns == (-20.272305, 3234.3)
    args = spec.env_args()
    assert (args["env_name"], args["type"]) == (HOPPER, 2)
    with pytest.raises(InputError, match="no scripted expert"):
        spec.make_expert()


def test_any_installed_env_id_resolves() -> None:
    spec = get_task("InvertedPendulum-v5")
    assert spec.score_kind == "return" and spec.act_layout.dim == 1
    assert spec.reference_returns is None


@pytest.mark.parametrize(("name", "message"), [
    ("Hopper-v9", "not an installed gymnasium env id.*v5"),
    ("NoSuchEnv-v0", "not an installed gymnasium env id"),
    ("CartPole-v1", "action space is Discrete"),
])
def test_bad_env_ids(name: str, message: str) -> None:
    with pytest.raises(InputError, match=message):
        get_task(name)


def test_plan_is_fixed_and_depends_on_the_eval_seed() -> None:
    spec = get_task(HOPPER)
    plan = spec.eval_plan(0)
    assert [(t.ic, t.trial) for t in plan] == [(e, 0) for e in range(10)]
    assert len({t.reset_seed for t in plan}) == 10
    assert plan == spec.eval_plan(0)
    assert {t.reset_seed for t in plan}.isdisjoint(t.reset_seed for t in spec.eval_plan(1))


def test_evaluation_scores_returns_reproducibly() -> None:
    policy = Constant(np.zeros(3))
    first = evaluate(policy, HOPPER, 0)
    again = evaluate(policy, HOPPER, 0)
    assert first.trials == again.trials and first.n_trials == 10
    assert all(t.success is None and t.ret is not None for t in first.trials)
    # the same episodes by hand, with gymnasium's own env
    env = gymnasium.make(HOPPER)
    for trial, spec in zip(first.trials, get_task(HOPPER).eval_plan(0), strict=True):
        env.reset(seed=spec.reset_seed)
        total, steps, done = 0.0, 0, False
        while not done:
            _, reward, terminated, truncated, _ = env.step(np.zeros(3))
            total, steps, done = total + reward, steps + 1, terminated or truncated
        assert (trial.steps, trial.ret) == (steps, pytest.approx(total, rel=1e-12))
    row = first.to_dict()
    assert row["score_kind"] == "return" and row["mean_return"] == pytest.approx(first.returns.mean())
    assert "success" not in row["trials"][0]


def test_actions_are_clipped_to_the_action_space() -> None:
    inside, outside = (evaluate(Constant(np.full(3, a)), HOPPER, 3) for a in (1.0, 5.0))
    assert [t.steps for t in inside.trials] == [t.steps for t in outside.trials]
    assert inside.returns == pytest.approx(outside.returns, rel=1e-12)
