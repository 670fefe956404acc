"""Run in a subprocess by test_identity.py: train, label, act and collect, then print digests as JSON.

`python tests/numerics/numerics_probe.py THREADS` from the repository root, under whatever environment the
test gives it (MKL_CBWR, ATEN_CPU_CAPABILITY, NPY_DISABLE_CPU_FEATURES, ...).
"""

import hashlib
import json
import sys
from pathlib import Path

sys.path[:0] = [str(Path(__file__).resolve().parents[2]), str(Path(__file__).resolve().parents[1] / "baselines")]

import torch  # noqa: E402  (first, as a user's script might: the pin must still hold)

torch.set_num_threads(int(sys.argv[1]))

import numpy as np  # noqa: E402
from baselines_synthetic import linear_demos, linear_system  # noqa: E402

from baselines import ccil, numerics  # noqa: E402
from baselines.registry import get_method  # noqa: E402
from tasks.datasets import collect_demos  # noqa: E402


def digest(arrays) -> str:
    h = hashlib.sha256()
    for a in arrays:
        h.update(np.ascontiguousarray(a.detach().numpy() if isinstance(a, torch.Tensor) else a).tobytes())
    return h.hexdigest()


demos = linear_demos(linear_system(obs_dim=12, act_dim=4), num_demos=40)
out: dict[str, str] = {}
for method in ("bc", "noise_bc"):  # the default 256x256 policy network
    fit = get_method(method).fit(demos, {"train_steps": 20}, seed=7)
    out[method] = digest(fit.policy.net.parameters())
    out[method + "_act"] = digest([fit.policy.act(demos.obs[:300], np.arange(300) % 48)])
config = {"dynamics_steps": 15, "lipschitz": 2.0, "train_steps": 15, "quantile": 0.5}  # 2x512 dynamics
out["dynamics"] = digest(ccil.train_dynamics(demos, config, seed=1).net.parameters())
fit = get_method("ccil").fit(demos, config, seed=7)
out["ccil"] = digest(fit.policy.net.parameters())
out["labels"] = digest([fit.diagnostics[k] for k in ("label_state", "label_bound", "local_lipschitz")])
episodes, _ = collect_demos("GraspCube", 2, seed=0)  # MuJoCo and numpy
out["dataset"] = digest([e.arrays[k] for e in episodes for k in sorted(e.arrays)])
out["numerics"] = numerics.describe()
print(json.dumps(out))
