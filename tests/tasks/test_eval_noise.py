"""Evaluation noise `mix` (the CCIL reference's evaluation): what the policy sees and what the env gets, the
samples of a Box, reproducibility per trial, and its place in a study's cells and record."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest

from benchmark.study.protocol import evaluate
from tasks.errors import InputError
from tasks.eval_noise import MixingNoise, check_eval_noise, sample_box, with_eval_noise
from tasks.registry import get_task
from tasks.seeding import derive_seed

HOPPER = "Hopper-v5"


class Recorder:
    """A policy that sends fixed actions and keeps what it saw."""

    def __init__(self, action: np.ndarray):
        self.action = np.asarray(action, dtype=np.float32)
        self.seen: list[np.ndarray] = []

    def reset(self, num_envs: int, seed: int | None = None) -> None:
        pass

    def act(self, observations: np.ndarray, env_ids: np.ndarray | None = None) -> np.ndarray:
        self.seen.append(np.array(observations))
        return np.tile(self.action, (len(observations), 1))


def test_a_box_sample_follows_its_bounds() -> None:
    space = gymnasium.spaces.Box(low=np.array([-1.0, -np.inf, 2.0, -np.inf]),
                                 high=np.array([3.0, np.inf, np.inf, -5.0]), dtype=np.float64)
    rng = np.random.default_rng(0)
    draws = np.array([sample_box(space, rng) for _ in range(4000)])
    assert draws[:, 0].min() >= -1 and draws[:, 0].max() <= 3 and abs(draws[:, 0].mean() - 1) < 0.1  # uniform
    assert abs(draws[:, 1].mean()) < 0.1 and abs(draws[:, 1].std() - 1) < 0.05  # standard normal
    assert draws[:, 2].min() >= 2 and abs(draws[:, 2].mean() - 3) < 0.1  # 2 + Exp(1)
    assert draws[:, 3].max() <= -5 and abs(draws[:, 3].mean() + 6) < 0.1  # -5 - Exp(1)


def test_observations_and_actions_are_mixed_with_samples_of_their_spaces() -> None:
    n, seed, action = 0.25, 123, np.array([0.5, -0.5, 0.2])
    noisy = MixingNoise(gymnasium.make(HOPPER), n)
    plain = gymnasium.make(HOPPER)
    rng = np.random.default_rng(derive_seed("eval_noise", seed))  # the wrapper's draws, by hand
    obs, _ = noisy.reset(seed=seed)
    clean, _ = plain.reset(seed=seed)
    np.testing.assert_allclose(obs, clean * (1 - n) + n * sample_box(plain.observation_space, rng), rtol=1e-12)
    mixed = action * (1 - n) + n * sample_box(plain.action_space, rng)
    obs, reward, *_ = noisy.step(action)
    clean, clean_reward, *_ = plain.step(mixed)  # the env got the mixed action
    np.testing.assert_allclose(obs, clean * (1 - n) + n * sample_box(plain.observation_space, rng), rtol=1e-12)
    assert reward == clean_reward


def test_noisy_evaluation_is_reproducible_and_differs_from_the_clean_one() -> None:
    policy = Recorder(np.zeros(3))
    clean = evaluate(policy, HOPPER, 0)
    noisy, again = (evaluate(policy, HOPPER, 0, noise=("mix", 0.1)) for _ in range(2))
    assert noisy.trials == again.trials and noisy.trials != clean.trials
    assert noisy.to_dict()["eval_noise"] == "mix" and noisy.to_dict()["eval_noise_size"] == 0.1
    assert clean.to_dict()["eval_noise"] == "none"


@pytest.mark.parametrize(("kind", "size", "message"), [
    ("gauss", 0.1, "allowed: none, mix"), ("mix", 0.0, "in \\(0, 1\\]"), ("mix", 1.5, "in \\(0, 1\\]"),
    ("none", 0.1, "with eval_noise 'none'")])
def test_bad_noise_is_refused(kind: str, size: float, message: str) -> None:
    with pytest.raises(InputError, match=message):
        check_eval_noise(kind, size)


def test_no_noise_is_no_wrapper() -> None:
    env = get_task(HOPPER).make_env()
    assert with_eval_noise(env, "none", 0.0) is env


def test_a_studys_noise_is_in_its_cells_ids_and_params(tmp_path) -> None:
    from benchmark.record.tracking import cell_params
    from benchmark.study.design import load_study

    body = ('name = "n"\n{protocol}\n[hyperparameters.bc]\ntrain_steps = 5\n'
            '[[experiment]]\nname = "e"\ntasks = ["GraspCube"]\nmethods = ["bc"]\nnum_demos = [2]\nseeds = [0]\n')
    files = {}
    for name, protocol in (("clean", ""), ("mixed", '[protocol]\neval_noise = "mix"\neval_noise_size = 0.01'),
                           ("explicit", '[protocol]\neval_noise = "none"')):
        files[name] = tmp_path / f"{name}.toml"
        files[name].write_text(body.format(protocol=protocol))
    clean, mixed, explicit = (load_study(files[k]).cells[0] for k in ("clean", "mixed", "explicit"))
    assert clean.cell_id == explicit.cell_id != mixed.cell_id
    assert (mixed.eval_noise, mixed.eval_noise_size) == ("mix", 0.01)
    assert cell_params(mixed)["eval_noise"] == "mix" and cell_params(mixed)["eval_noise_size"] == "0.01"
    assert cell_params(clean)["eval_noise"] == "none"
    bad = tmp_path / "bad.toml"
    bad.write_text(body.format(protocol='[protocol]\neval_noise = "mix"'))
    with pytest.raises(InputError, match="bad.toml.*protocol.*eval_noise_size"):
        load_study(bad)
