"""The 16 x 3 protocol with the scripted experts."""

import numpy as np

from benchmark.study.protocol import evaluate
from tasks.registry import make_expert


class _Open:
    """A policy that holds the sticks open above home: never succeeds."""

    def reset(self, num_envs, seed=None):
        self.calls = []

    def act(self, observations, env_ids):
        self.calls.append(len(env_ids))
        out = np.zeros((len(observations), 8), dtype=np.float32)
        out[:, :3] = (0.0, 0.0, 0.08)
        out[:, 3] = 1.0
        out[:, 7] = 0.03
        return out


def test_expert_cube_succeeds_and_is_repeatable():
    a = evaluate(make_expert("GraspCube"), "GraspCube", 0, "expert")
    evaluate(_Open(), "GraspCube", 1)  # another evaluation in between (the envs are reused)
    b = evaluate(make_expert("GraspCube"), "GraspCube", 0, "expert")
    assert a.n_trials == 48 and len(a.per_ic) == 16
    assert a.success_rate >= 0.8
    assert a.to_dict() == b.to_dict()


def test_failing_policy_runs_to_time_limit_batched():
    policy = _Open()
    ev = evaluate(policy, "GraspCube", 1)
    assert ev.n_success == 0
    assert all(t.steps == 100 for t in ev.trials)
    assert policy.calls[0] == 48 and len(policy.calls) == 100  # one call per control step for all 48
