"""The training-length rule of the fair comparison: `expert_epochs` sets every method's policy steps from the
expert transitions alone (the same steps for BC, NoiseBC and CCIL on the same demos), and it is an added
hyperparameter (ids of cells that do not set it stay as they were)."""

from __future__ import annotations

import pytest
from baselines_synthetic import linear_demos, linear_system

from baselines import bc, ccil, noise_bc
from baselines.training import observe
from tasks.errors import InputError

POLICY = {"hidden_sizes": [16], "batch_size": 16}
DYNAMICS = {"dynamics_hidden_sizes": [16], "dynamics_steps": 50}


def policy_steps_taken(method, demos, config) -> int:
    """The optimizer steps of the last loop a fit ran (the policy's: every method trains it last)."""
    last: dict[str, int] = {}

    def count(what: str, step: int, steps: int, loss: float) -> None:
        last[what] = step

    with observe(count):
        method.fit(demos, config, seed=0)
    return last[next(k for k in last if k.endswith("policy"))]


def test_expert_epochs_give_every_method_the_same_steps_from_the_expert_rows():
    demos = linear_demos(linear_system(), num_demos=6, steps=10)  # 60 expert rows
    config = POLICY | {"expert_epochs": 8}
    expected = round(8 * len(demos.obs) / 16)  # 30
    # CCIL trains on its labels too (q = 1 keeps them all: 120 rows), but the labels add no steps
    taken = {m.METHOD.name: policy_steps_taken(m.METHOD, demos, config | extra)
             for m, extra in ((bc, {}), (noise_bc, {}), (ccil, DYNAMICS | {"quantile": 1.0}))}
    assert taken == {"bc": expected, "noise_bc": expected, "ccil": expected}
    # and the cost model counts the same steps from the cell's expert rows
    assert ccil.CCILConfig.from_dict(config | DYNAMICS).policy_steps(len(demos.obs)) == expected
    assert bc.BCConfig.from_dict(config).policy_steps(3 * len(demos.obs), len(demos.obs)) == expected


def test_expert_epochs_scale_with_the_data_and_train_steps_stay_the_default():
    config = bc.BCConfig.from_dict({"expert_epochs": 50})
    assert config.policy_steps(6157) == round(50 * 6157 / 512) == 601
    assert config.policy_steps(30785) == round(50 * 30785 / 512)
    assert bc.BCConfig().policy_steps(30785) == 3000
    assert "expert_epochs" in bc.BCConfig().to_dict() and "expert_epochs" not in bc.BCConfig().identity()
    assert config.identity()["expert_epochs"] == 50


@pytest.mark.parametrize("values, message", [({"expert_epochs": -1}, "expert_epochs"),
                                             ({"expert_epochs": 5, "train_epochs": 5}, "one schedule at a time")])
def test_bad_expert_epochs_are_refused_by_name(values, message):
    with pytest.raises(InputError, match=message):
        bc.BCConfig.from_dict(values)
