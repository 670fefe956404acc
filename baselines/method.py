"""What a method is to the rest of the benchmark: a name, a version, a config class and `fit`."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from baselines.config import MethodConfig
from tasks.errors import InputError

if TYPE_CHECKING:
    from tasks.datasets import Demos


@dataclass
class FitResult:
    policy: Any  # a tasks.policy.Policy with save(path)
    metrics: dict[str, float] = field(default_factory=dict)
    diagnostics: dict[str, np.ndarray] = field(default_factory=dict)
    train_seconds: float = 0.0


FitFn = Callable[..., FitResult]


@dataclass(frozen=True)
class Method:
    name: str
    version: int  # bump whenever the method's behaviour changes
    config_cls: type[MethodConfig]
    fit_fn: FitFn
    doc: str = ""

    def fit(self, demos: Demos, config: MethodConfig | dict[str, Any] | None, seed: int, *,
            dynamics: Any = None) -> FitResult:
        """Train on `demos` with `config` (an instance, a dict for from_dict, or None for the defaults)."""
        if not isinstance(config, self.config_cls):
            config = self.config_cls.from_dict(config if isinstance(config, dict) else None)
        check_demos(demos)
        start = time.perf_counter()
        result = self.fit_fn(demos, config, int(seed), dynamics=dynamics)
        result.train_seconds = time.perf_counter() - start
        return result

    def meta(self, demos: Demos, config: MethodConfig, seed: int) -> dict[str, Any]:
        """What a saved policy records about how it was made."""
        return {"method": self.name, "method_version": self.version, "config": config.to_dict(),
                "seed": seed, "task": getattr(demos, "task", None),
                "task_version": getattr(demos, "task_version", None), "num_demos": int(demos.num_demos),
                "dataset_sha256": getattr(demos, "sha256", None)}


def check_demos(demos: Demos) -> None:
    """InputError for a dataset nothing can be trained on."""
    name = f"dataset of task {getattr(demos, 'task', '?')!r}"
    if len(demos.obs) == 0 or demos.num_demos == 0:
        raise InputError(f"{name}: it holds no transitions (num_demos={demos.num_demos}); need at least 1 demo")
    for field_name in ("obs", "next_obs", "actions"):
        array = getattr(demos, field_name)
        if not np.isfinite(array).all():
            bad = int((~np.isfinite(array)).any(axis=1).sum())
            raise InputError(f"{name}: `{field_name}` holds NaN or infinite values in {bad} row(s)")
    if demos.obs.shape[1] != demos.obs_layout.dim or demos.actions.shape[1] != demos.act_layout.dim:
        raise InputError(f"{name}: obs/actions widths {demos.obs.shape[1]}/{demos.actions.shape[1]} do not match "
                         f"the layouts ({demos.obs_layout.dim}/{demos.act_layout.dim})")
