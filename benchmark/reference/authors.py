"""The CCIL authors' dynamics model and corrective labels, computed by their own code from a checkout of
personalrobotics/CCIL at a pinned commit, beside this harness's on the same transitions.

Their code is imported from the checkout, never copied: `correct_il/` and the checkout's root go on sys.path for
the duration of `authors_code(...)`, with three things in place so that it runs on a CPU without their
environment: `gym` and `d4rl` stand-ins (their `utils.py` and `envs/__init__.py` import them for env
registration only; nothing here makes an env), and their hard-coded `cuda` (`gen_aug_label.pack_data('cuda',
...)` inside `label_error`) sent to the CPU. Their data loader is not used: it unpickles the data file, and this
harness reads untrusted files only through its restricted reader (`tasks.sources.ccil_pickle`); the arrays are
the same transitions (per trajectory obs[:-1], actions[:-1] -> obs[1:], `utils.build_dataset`).

What runs of theirs (`their_labels`): `utils.seed`, `models.nn_dynamics.WorldModel(...).fit_dynamics` with the
dynamics section of the checkout's `config/<task>.yml` (device cpu; `train_epochs` may be shortened), the label
generator their config's `aug.type` names (`gen_aug_label.choose_augmentation`) per transition as their `main`
loops, `gen_aug_label.label_error` (local L of their s + f at the expert point x the raw (s, a) distance), and
their selection rule (`utils.load_demo_for_policy`: `label_err <= np.quantile(label_err, label_err_quantile)`,
and `||s_G - s*|| < epsilon` where their config sets one). The harness's (`harness_labels`): `baselines.ccil`
with the `authors` experiment's configuration of `locomotion_reference` (filter: the branch's `raw_quantile`).
`compare` puts the two side by side transition by transition.

Their BC (`their_bc`, issue 39): their `train_bc_policy.main` itself, in an environment with d3rlpy 1.1.1 (their
fork's version; `tox -e d3rlpy`, docs/reference.md), on the command line their scripts give it (`config/<task>.yml
seed S policy.naive true output.location DIR`): plain BC trains on the expert transitions alone, d3rlpy's BC with
their config's policy section (lr 1e-3, batch 512, 200 epochs; d3rlpy's default encoder 256x256 ReLU, a tanh head,
a standard scaler on observations and a min-max one on actions) and writes `policy.pt`, d3rlpy's TorchScript of
the policy with both scalers inside. Two things differ from their run, neither of which touches the training:
their data loader's unpickling is replaced by this harness's restricted reader (their `utils.load_data` is given
the same arrays, built by their `utils.build_dataset`), and their `use_gpu=True` is sent to the CPU.
"""

from __future__ import annotations

import contextlib
import importlib
import subprocess
import sys
import types
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tasks.errors import InputError

CHECKOUT_ENV = "CCIL_AUTHORS_CHECKOUT"  # where the tests find a checkout (they skip without one)
D3RLPY_PYTHON_ENV = "CCIL_D3RLPY_PYTHON"  # a Python with d3rlpy 1.1.1 (tox -e d3rlpy), for their BC
# The commits read side by side with this harness (issue 39): main, and the branch whose Hopper config filters.
PINNED = {"5a9e3c169874f876419953105fcba88cb5a3695e": "main",
          "dc7068af27d78f4a68a66d9789719a79074e3fea": "label-filtering"}
_THEIR_MODULES = ("utils", "envs", "models", "gen_aug_label", "CustomBC", "train_bc_policy", "correct_il", "gym",
                  "d4rl")


def checkout_commit(checkout: Path) -> str:
    """The commit checked out at `checkout`, if it is one of PINNED; InputError otherwise (naming the allowed)."""
    checkout = Path(checkout)
    if not (checkout / "correct_il" / "gen_aug_label.py").is_file():
        raise InputError(f"--checkout {checkout}: not a checkout of personalrobotics/CCIL (no "
                         "correct_il/gen_aug_label.py); clone https://github.com/personalrobotics/CCIL")
    try:
        commit = subprocess.run(["git", "-C", str(checkout), "rev-parse", "HEAD"], capture_output=True, text=True,
                                check=True, timeout=30).stdout.strip()
    except (OSError, subprocess.SubprocessError) as exc:
        raise InputError(f"--checkout {checkout}: its commit cannot be read ({exc})") from None
    if commit not in PINNED:
        allowed = ", ".join(f"{c[:7]} ({b})" for c, b in PINNED.items())
        raise InputError(f"--checkout {checkout}: at commit {commit[:12]}; allowed (pinned): {allowed}")
    return commit


def _stand_ins() -> dict[str, types.ModuleType]:
    """`gym` and `d4rl` as far as the authors' imports touch them: an env registry that registers nothing."""
    gym = types.ModuleType("gym")
    gym.envs = types.SimpleNamespace(registry=types.SimpleNamespace(env_specs={}))
    registration = types.ModuleType("gym.envs.registration")
    registration.register = lambda *args, **kwargs: None
    envs = types.ModuleType("gym.envs")
    envs.registration, envs.registry = registration, gym.envs.registry
    gym.envs = envs

    def make(*args: Any, **kwargs: Any) -> None:
        raise RuntimeError("the gym stand-in makes no env: the instrument trains and labels only")

    gym.make = make
    gym.Env = type("Env", (), {})  # an annotation in their utils.evaluate_on_environment
    return {"gym": gym, "gym.envs": envs, "gym.envs.registration": registration, "d4rl": types.ModuleType("d4rl")}


@contextlib.contextmanager
def authors_code(checkout: Path) -> Iterator[types.SimpleNamespace]:
    """Their modules (`utils`, `nn_dynamics`, `gen_aug_label`) imported from `checkout` for the block, with the
    stand-ins and the CPU patch of the module docstring; sys.path and sys.modules are restored after it."""
    checkout = Path(checkout).resolve()
    checkout_commit(checkout)
    saved_path = list(sys.path)
    saved = {name: mod for name, mod in sys.modules.items() if name.split(".")[0] in _THEIR_MODULES}
    for name in saved:
        del sys.modules[name]
    sys.modules.update(_stand_ins())
    sys.path[:0] = [str(checkout / "correct_il"), str(checkout)]
    try:
        utils = importlib.import_module("utils")
        nn_dynamics = importlib.import_module("models.nn_dynamics")
        labels = importlib.import_module("gen_aug_label")
        cpu = labels.pack_data
        labels.pack_data = lambda device, *arrays: cpu("cpu", *arrays)  # their label_error asks for 'cuda'
        yield types.SimpleNamespace(utils=utils, nn_dynamics=nn_dynamics, labels=labels, checkout=checkout)
    finally:
        sys.path[:] = saved_path
        for name in [n for n in sys.modules if n.split(".")[0] in _THEIR_MODULES]:
            del sys.modules[name]
        sys.modules.update(saved)


def their_config(code: types.SimpleNamespace, task: str = "hopper") -> Any:
    """The checkout's config/<task>.yml as their code reads it (their `Namespace`: attribute access)."""
    import yaml

    return code.utils.Namespace(yaml.safe_load(_config_path(code, task).read_text()))


def _config_path(code: types.SimpleNamespace, task: str) -> Path:
    path = code.checkout / "config" / f"{task}.yml"
    if not path.is_file():
        raise InputError(f"{path}: no such config in the checkout")
    return path


@dataclass(frozen=True)
class LabelSet:
    """One side's labels, one row per expert transition (BackTrack-style generators: one label each)."""

    source_states: np.ndarray  # s* [n, obs_dim]
    source_actions: np.ndarray  # a* [n, act_dim]
    states: np.ndarray  # s_G [n, obs_dim]
    actions: np.ndarray  # a_G [n, act_dim]
    score: np.ndarray  # local L x distance, raw units (their label_error; the harness's raw_error) [n]
    kept: np.ndarray  # the side's own selection [n] (bool)
    train_mse: float  # the dynamics model's mean squared error of the raw next state over the transitions


def transitions(data: Path, num_demos: int = 0) -> Any:
    """The data file's transitions through the harness's restricted reader (Hopper-v5's layout)."""
    from tasks.registry import get_task
    from tasks.sources import load, resolve

    task = get_task("Hopper-v5")
    ref = resolve("ccil_pickle", str(data), task)
    return load(ref, task, num_demos or ref.num_demos)


def their_labels(checkout: Path, demos: Any, seed: int, epochs: int | None = None, task: str = "hopper") -> LabelSet:
    """Their dynamics model (config/<task>.yml's dynamics, `epochs` in place of train_epochs where given) and their
    labels, error scores and selection, computed by their code on `demos`' transitions, on the CPU."""
    import torch

    with authors_code(checkout) as code:
        config = their_config(code, task)
        d = config.dynamics
        code.utils.seed(seed)
        model = code.nn_dynamics.WorldModel(demos.obs.shape[1], demos.actions.shape[1], d_config=d,
                                            hidden_size=d.layers, fit_lr=d.lr, fit_wd=d.weight_decay, device="cpu",
                                            activation=d.activation)
        model.fit_dynamics(demos.obs, demos.actions, demos.next_obs, batch_size=d.batch_size,
                           train_epochs=d.train_epochs if epochs is None else epochs, set_transformations=True)
        generate = code.labels.choose_augmentation(config.aug)
        s, a, sp = code.labels.pack_data("cpu", demos.obs, demos.actions, demos.next_obs)
        states = []
        for i in range(len(s)):  # their main's loop, one transition at a time
            succeeded, _, (s_gen, _, _), _ = generate(model, (s[i], a[i], sp[i]))
            if not succeeded:
                raise InputError(f"their generator {config.aug.type!r} failed at transition {i}; the comparison "
                                 "needs one label per transition")
            states.append(np.asarray(s_gen, dtype=np.float32).reshape(-1))
        states = np.stack(states)
        info = code.labels.label_error(model, states, demos.actions, demos.obs, demos.actions, 1024)
        score = np.asarray(info["label_err"], dtype=np.float64)
        kept = np.ones(len(score), dtype=bool)
        if getattr(config.aug, "label_err_quantile", None):
            kept &= score <= np.quantile(score, config.aug.label_err_quantile)
        if getattr(config.aug, "epsilon", None):
            kept &= np.linalg.norm(states - demos.obs, axis=1) < config.aug.epsilon
        with torch.no_grad():
            predicted = model.predict(demos.obs, demos.actions).numpy()
    mse = float(np.mean((predicted.astype(np.float64) - demos.next_obs) ** 2))
    return LabelSet(demos.obs, demos.actions, states, demos.actions.copy(), score, kept, mse)


def harness_labels(demos: Any, seed: int, epochs: int | None = None, selection: str = "raw_quantile") -> LabelSet:
    """The harness's labels on the same transitions: `locomotion_reference`'s authors configuration of CCIL
    (`epochs` in place of its 200 dynamics epochs where given), kept by `selection` (raw_quantile at 0.8: the
    branch's rule; absolute: epsilon 10)."""
    import torch

    from baselines import ccil
    from baselines.selection import select

    config = ccil.CCILConfig.from_dict({
        "lipschitz": "inf", "soft_lipschitz": 2.0, "soft_lipschitz_weight": 5e-4, "soft_lipschitz_eps": 3e-4,
        "soft_lipschitz_samples": 5, "dynamics_epochs": 200 if epochs is None else epochs, "dynamics_batch_size": 512,
        "generator": "backtrack", "label_selection": selection, "quantile": 0.8, "label_epsilon": 10.0})
    model = ccil.train_dynamics(demos, config, seed)
    labels = ccil.generate_labels(model, demos, config, seed)
    score = ccil.raw_error(model, labels)
    distance = np.linalg.norm(labels.states.astype(np.float64) - labels.source_states, axis=1)
    kept, _ = select(selection, config.quantile, labels.local_lipschitz, labels.distance, labels.bound, distance,
                     config.label_epsilon, score)
    s, a = torch.as_tensor(demos.obs), torch.as_tensor(demos.actions)
    predicted = (s + model.predict_delta(s, a)).numpy()
    mse = float(np.mean((predicted.astype(np.float64) - demos.next_obs) ** 2))
    return LabelSet(labels.source_states, labels.source_actions, labels.states, labels.actions, score, kept, mse)


def _quantiles(x: np.ndarray) -> dict[str, float]:
    return {f"p{q}": float(np.percentile(x, q)) for q in (5, 50, 95)} | {"max": float(np.max(x)),
                                                                        "mean": float(np.mean(x))}


def compare(theirs: LabelSet, ours: LabelSet) -> dict[str, Any]:
    """Their labels against the harness's, transition by transition (the same expert transitions, in order)."""
    if theirs.source_states.shape != ours.source_states.shape or not np.array_equal(theirs.source_states,
                                                                                     ours.source_states):
        raise ValueError("the two label sets are not of the same transitions in the same order")
    deviation = np.linalg.norm(theirs.states.astype(np.float64) - ours.states, axis=1)
    out: dict[str, Any] = {"transitions": len(deviation)}
    for side, labels in (("theirs", theirs), ("harness", ours)):
        distance = np.linalg.norm(labels.states.astype(np.float64) - labels.source_states, axis=1)
        out[side] = {"label_distance": _quantiles(distance), "score": _quantiles(labels.score),
                     "kept": int(labels.kept.sum()), "kept_fraction": float(labels.kept.mean()),
                     "dynamics_train_mse": labels.train_mse}
    both = theirs.kept & ours.kept
    either = theirs.kept | ours.kept
    worst = int(np.argmax(deviation))
    out["label_deviation"] = _quantiles(deviation) | {"largest_at": worst}
    out["kept_both"] = int(both.sum())
    out["kept_agreement"] = float((theirs.kept == ours.kept).mean())
    out["kept_jaccard"] = float(both.sum() / either.sum()) if either.any() else 1.0
    ranks = [np.argsort(np.argsort(x)) for x in (theirs.score, ours.score)]
    out["score_rank_correlation"] = float(np.corrcoef(*ranks)[0, 1])
    return out


def describe(figures: dict[str, Any]) -> str:
    """A few lines for the command line."""
    lines = [f"{figures['transitions']} transitions"]
    for side in ("theirs", "harness"):
        f = figures[side]
        lines.append(f"  {side}: dynamics train MSE {f['dynamics_train_mse']:.3g}; ||s_G - s*|| median "
                     f"{f['label_distance']['p50']:.3g}, p95 {f['label_distance']['p95']:.3g}, max "
                     f"{f['label_distance']['max']:.3g}; score median {f['score']['p50']:.3g}, p95 "
                     f"{f['score']['p95']:.3g}; kept {f['kept']} ({f['kept_fraction']:.1%})")
    d = figures["label_deviation"]
    lines.append(f"  ||s_G(theirs) - s_G(harness)||: median {d['p50']:.3g}, p95 {d['p95']:.3g}, largest {d['max']:.3g} "
                 f"(transition {d['largest_at']}); kept by both {figures['kept_both']}, same decision on "
                 f"{figures['kept_agreement']:.1%} (Jaccard {figures['kept_jaccard']:.3f}); rank correlation of the "
                 f"scores {figures['score_rank_correlation']:.3f}")
    return "\n".join(lines)


def _trajectory_dicts(data: Path) -> list[dict[str, np.ndarray]]:
    """The data file's trajectories as their loader's unpickling would give them, read by the harness's restricted
    reader (Hopper-v5's checks: dimensions, finite values) instead."""
    from tasks.registry import get_task
    from tasks.sources import SOURCES, resolve

    task = get_task("Hopper-v5")
    resolve("ccil_pickle", str(data), task)  # refuses a bad file before any work, naming it
    read = SOURCES.load("ccil_pickle").read(Path(data), task)
    return [{"observations": o, "actions": a} for o, a in zip(read.observations, read.actions, strict=True)]


def their_bc(checkout: Path, data: Path, seed: int, out: Path, epochs: int | None = None,
             task: str = "hopper") -> Path:
    """Train their plain BC with their `train_bc_policy.main` (module docstring) at `seed`, their output tree under
    `out`; `epochs` in place of their config's policy.train_epochs where given. Returns their `policy.pt`."""
    import d3rlpy  # noqa: F401  (imported with the real gym before the block's stand-ins replace it)

    trajectories = _trajectory_dicts(data)
    overrides = ["seed", str(seed), "policy.naive", "true", "output.location", str(Path(out).resolve())]
    if epochs is not None:
        overrides += ["policy.train_epochs", str(epochs)]
    saved_argv = sys.argv
    with authors_code(checkout) as code:
        config_path = _config_path(code, task)
        custom = importlib.import_module("CustomBC")
        train = importlib.import_module("train_bc_policy")
        code.utils.load_data = lambda *args: code.utils.build_dataset(trajectories)  # in place of their unpickling
        on_gpu = custom.CustomBC
        custom.CustomBC = lambda **kwargs: on_gpu(**{**kwargs, "use_gpu": False})  # their use_gpu=True
        sys.argv = ["train_bc_policy.py", str(config_path), *overrides]
        try:
            config = code.utils.parse_config(train.construct_parser())
            train.main()
        finally:
            sys.argv = saved_argv
    policy = Path(config.output.policy) / "policy.pt"
    if not policy.is_file():
        raise RuntimeError(f"their train_bc_policy wrote no {policy}")
    return policy
