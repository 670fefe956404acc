"""Direct tests of what small, realistic bugs would break (issue 38: each of these bugs once passed every
other test): the import's digests (whole manifest and per file), the trial and policy seeds, NoiseBC's noisy
fraction, the quantile's floor guard, each part of the pooled claim test, and every hyperparameter in a cell
id. Each test fails on its bug alone."""

from __future__ import annotations

import ast
import dataclasses
import json
import math
import shutil
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import ttest_rel

from benchmark.stats import statistics as st
from tasks.errors import InputError


# --- the import's digests: an edit no content check sees -------------------------------------------------
@pytest.fixture(scope="module")
def export() -> Path:
    """A published record's export, small: the partial locomotion_authors (10 cells)."""
    return Path(__file__).parent / "reports" / "data" / "locomotion_authors_partial"


def test_an_edited_manifest_field_is_caught_by_the_whole_digest_alone(export: Path, tmp_path: Path) -> None:
    from benchmark.record.transfer import MANIFEST, read_export

    bad = tmp_path / "bad"
    shutil.copytree(export, bad)
    manifest = json.loads((bad / MANIFEST).read_text())
    other = {"all": "figures", "figures": "none", "none": "all"}[manifest["diagnostics"]]
    (bad / MANIFEST).write_text(json.dumps({**manifest, "diagnostics": other}))  # no file changed
    read_export(bad, verify_digests=False)  # every other check passes
    with pytest.raises(InputError, match=r"manifest.json: its sha256 .* is not that of its fields"):
        read_export(bad)


@pytest.mark.parametrize("edit", ["run_json_tag", "diagnostics"])
def test_an_edited_file_is_caught_by_its_digest_alone(export: Path, tmp_path: Path, edit: str) -> None:
    """An edited tag in run.json, or an edited diagnostics array: no content check reads either."""
    from benchmark.record.transfer import read_export

    bad = tmp_path / "bad"
    shutil.copytree(export, bad)
    if edit == "run_json_tag":
        path = next(bad.glob("cells/*/run.json"))
        data = json.loads(path.read_text())
        data["tags"]["mlflow.note.content"] = "edited"
        path.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")
    else:
        path = next(bad.glob("cells/*/ccil_diagnostics.npz"))
        with np.load(path) as arrays:
            values = {k: arrays[k] for k in arrays.files}
        key = next(k for k, v in values.items() if v.dtype.kind == "f" and v.size)
        values[key] = values[key] + 1.0
        np.savez_compressed(path, **values)
    read_export(bad, verify_digests=False)  # every other check passes
    with pytest.raises(InputError, match=rf"{path}: its sha256 differs from the one manifest.json lists"):
        read_export(bad)


# --- seeds ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("task", ["GraspCube", "GearInsertion", "Lift", "NutAssemblySquare"])
def test_every_trial_of_a_plan_has_its_own_reset_seed(task: str) -> None:
    """The chopstick and robosuite plans: 48 distinct reset seeds, each (task, ic, trial, eval_seed)'s."""
    from tasks.registry import get_task
    from tasks.seeding import trial_seed

    spec = get_task(task)
    for eval_seed in (0, 1):
        plan = spec.eval_plan(eval_seed)
        assert len(plan) == 48 and len({t.reset_seed for t in plan}) == 48
        assert [t.reset_seed for t in plan] == [trial_seed(spec.name, t.ic, t.trial, eval_seed) for t in plan]
    assert not {t.reset_seed for t in spec.eval_plan(0)} & {t.reset_seed for t in spec.eval_plan(1)}


class _Recording:
    """A policy that holds still (the observed pose as its target) and records the seeds it is reset with."""

    def __init__(self, task: str):
        from tasks.registry import get_task
        from tests.torch_policies import hold_still

        self.inner, self.seeds = hold_still(get_task(task)), []

    def reset(self, num_envs: int, seed: int | None = None) -> None:
        self.seeds.append(seed)
        self.inner.reset(num_envs, seed)

    def act(self, observations: np.ndarray, env_ids: np.ndarray) -> np.ndarray:
        return self.inner.act(observations, env_ids)


def test_the_policy_seed_is_the_evaluation_seeds() -> None:
    from benchmark.study.protocol import evaluate, policy_seed

    assert policy_seed("GraspCube", 0) != policy_seed("GraspCube", 1)
    seen = {}
    for eval_seed in (0, 1):
        policy = _Recording("GraspCube")
        evaluate(policy, "GraspCube", eval_seed, processes=1)
        assert set(policy.seeds) == {policy_seed("GraspCube", eval_seed)}
        seen[eval_seed] = policy.seeds[0]
    assert seen[0] != seen[1]


# --- NoiseBC's noisy fraction ----------------------------------------------------------------------------
def _noise_bc_weights(fraction: float) -> bytes:
    from baselines.registry import get_method
    from tests.baselines.baselines_synthetic import pose_demos

    method = get_method("noise_bc")
    config = method.config_cls.from_dict({"train_steps": 20, "hidden_sizes": [8], "batch_size": 8,
                                          "noise_std": 0.5, "noise_fraction": fraction})
    policy = method.fit(pose_demos(), config, 0).policy
    return b"".join(t.detach().numpy().tobytes() for t in policy.net.state_dict().values())


def test_noise_bc_puts_noise_on_its_fraction_of_each_minibatch_only() -> None:
    """Half the minibatch noisy trains another network than all of it or none of it (the same draws)."""
    none, half, whole = (_noise_bc_weights(f) for f in (0.0, 0.5, 1.0))
    assert half != whole and half != none and whole != none


# --- the quantile's floor guard ---------------------------------------------------------------------------
def test_the_quantile_keeps_floor_q_n_where_q_n_is_a_whole_number_in_floats_just_below() -> None:
    from baselines.selection import select_quantile

    assert 0.29 * 100 < 29 and select_quantile(np.arange(100.0), 0.29).sum() == 29
    for n in range(1, 201):
        for k in range(101):
            q = k / 100
            assert select_quantile(np.zeros(n), q).sum() == math.floor(Fraction(k, 100) * n), (n, q)


# --- the pooled claim test, part by part ------------------------------------------------------------------
RNG = np.random.default_rng(11)
A, B = RNG.random((6, 4)), RNG.random((6, 4))  # 6 replicates x 4 levels
POOLED = st.compare_pooled_rates(A, B, 48)


def test_pooled_differences_are_per_replicate_means_over_the_levels() -> None:
    assert POOLED.n_replicates == 6 and POOLED.n_levels == 4
    np.testing.assert_allclose(POOLED.differences, (A - B).mean(axis=1), rtol=0, atol=1e-15)


def test_pooled_mean_difference_is_the_mean_of_the_replicates() -> None:
    assert POOLED.mean_difference == pytest.approx(float((A - B).mean(axis=1).mean()), abs=1e-15)


def test_pooled_p_is_the_paired_t_over_replicate_means() -> None:
    assert POOLED.p_value == pytest.approx(ttest_rel(A.mean(axis=1), B.mean(axis=1)).pvalue, rel=1e-12)


def test_pooled_interval_is_the_t_interval_that_inverts_it() -> None:
    low, high = ttest_rel(A.mean(axis=1), B.mean(axis=1)).confidence_interval()
    assert (POOLED.ci_low, POOLED.ci_high) == (pytest.approx(low, rel=1e-12), pytest.approx(high, rel=1e-12))


def test_pooled_sign_flip_p_is_over_the_replicates_differences() -> None:
    d = (A - B).mean(axis=1)  # all 2**6 sign patterns of the 6 replicates' differences, none of the cells'
    want = np.mean([abs(np.mean(d * (1 - 2 * np.array(s)))) >= abs(d.mean()) - 1e-12 for s in np.ndindex(*(2,) * 6)])
    assert POOLED.p_sign_flip == pytest.approx(want, abs=1e-15) and POOLED.p_sign_flip >= 2 / 64


def test_pooled_equal_differences_use_the_binomial_floor_of_all_the_levels_trials() -> None:
    """Every replicate's difference the same: the variance floor is binomial over n_trials x levels trials."""
    b = np.full((4, 3), 0.5)
    a = b + 0.125
    pooled = st.compare_pooled_rates(a, b, 48)
    assert pooled.p_value == pytest.approx(st.seed_t_test(a.mean(axis=1), b.mean(axis=1), 48 * 3), rel=1e-12)
    assert pooled.p_value != pytest.approx(st.seed_t_test(a.mean(axis=1), b.mean(axis=1), 48), rel=1e-3)


# --- every hyperparameter in a cell id --------------------------------------------------------------------
def _other_values(config_cls: type, field: str, default: object) -> list[object]:
    if isinstance(default, bool):
        return [not default]
    if isinstance(default, int):
        return [default + 1, default * 2, max(default - 1, 0), 1]
    if isinstance(default, float):
        return [1.0, 0.5] if math.isinf(default) else [default * 2 if default else 0.1, default / 2, 0.5, 1.0, 0.0]
    if isinstance(default, list | tuple):
        return [[*default, default[-1]] if default else [8], list(default[:-1])]
    try:  # a choice: the values its error names
        config_cls.from_dict({field: "no such value"})
    except InputError as exc:
        return [v for v in ast.literal_eval(str(exc).split("one of ")[-1]) if v != default]
    return []


@pytest.mark.parametrize("method", ["bc", "noise_bc", "ccil"])
def test_every_hyperparameter_moves_the_cell_id(method: str) -> None:
    """Each hyperparameter set to another valid value makes another cell (an added one too, once off its
    default); a cell id that left one out would make two configurations one cell."""
    from baselines.registry import get_method
    from benchmark.study.design import make_cell
    from tasks.registry import get_task

    spec, task = get_method(method), get_task("GraspCube")

    def cell_id(values: dict) -> str:
        return make_cell("agent", task, spec, 10, 0, 0, 0, spec.config_cls.from_dict(values)).cell_id

    base = cell_id({})
    fields = dataclasses.fields(spec.config_cls)
    for f in fields:
        default = getattr(spec.config_cls(), f.name)
        for value in _other_values(spec.config_cls, f.name, default):
            try:
                moved = cell_id({f.name: value})
            except InputError:
                continue  # not a valid value alone (it needs another field set too)
            assert moved != base, f"{method}.{f.name} = {value!r} makes the cell of the defaults"
            break
        else:
            pytest.fail(f"{method}.{f.name}: no other valid value found to try")
