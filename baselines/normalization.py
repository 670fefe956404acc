"""Per-dimension affine normalisation: z = (x - mean) / scale.

Convention (one for every network here): centre on the mean, scale by the standard deviation. A dim whose
spread is (numerically) zero keeps scale 1 and is flagged in `mask` as constant: inputs are then only
centred, and a model's output in that dim is forced to the mean (its target never varies).
`fit(..., by="range")` instead maps the data's [min, max] to [-1, 1] (a policy's tanh head, `action_head = "tanh"`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

# A dim is constant if its std is below this fraction of its magnitude (float32 data round-off).
_REL_SPREAD = 1e-6
_ABS_SPREAD = 1e-9


@dataclass(frozen=True)
class Normalizer:
    mean: torch.Tensor  # float32 [d]
    scale: torch.Tensor  # float32 [d], 1 where constant
    mask: torch.Tensor  # float32 [d], 1 = varies, 0 = constant

    @classmethod
    def fit(cls, data: np.ndarray | torch.Tensor, skip: slice | list[int] | None = None,
            by: str = "std", floor: float = 0.0) -> Normalizer:
        """Statistics of `data` [n, d]; dims in `skip` are left as they are (mean 0, scale 1).
        `by` = "std": centre on the mean, scale by the std; "range": centre on the midpoint of [min, max],
        scale by half the range (the data then spans [-1, 1]). `floor` > 0: no varying dim's scale is
        below it (in the data's units), so a dim with a tiny spread does not magnify its small steps."""
        x = torch.as_tensor(np.asarray(data, dtype=np.float64))
        if by == "range":
            low, high = x.min(0).values, x.max(0).values
            mean, spread = (high + low) / 2, (high - low) / 2
        else:
            mean, spread = x.mean(0), x.std(0, correction=0)
        varies = spread > (_ABS_SPREAD + _REL_SPREAD * mean.abs())
        scale = torch.where(varies, spread, torch.ones_like(spread))
        if floor > 0:
            scale = torch.where(varies, scale.clamp(min=floor), scale)
        if skip is not None:
            mean[skip], scale[skip], varies[skip] = 0.0, 1.0, True
        return cls(mean.float(), scale.float(), varies.float())

    @classmethod
    def identity(cls, dim: int) -> Normalizer:
        return cls(torch.zeros(dim), torch.ones(dim), torch.ones(dim))

    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.mean) / self.scale

    def denormalize(self, z: torch.Tensor) -> torch.Tensor:
        return z * self.scale + self.mean

    def state_dict(self, prefix: str) -> dict[str, torch.Tensor]:
        return {f"{prefix}.mean": self.mean, f"{prefix}.scale": self.scale, f"{prefix}.mask": self.mask}

    @classmethod
    def from_state_dict(cls, tensors: dict[str, torch.Tensor], prefix: str) -> Normalizer:
        return cls(tensors[f"{prefix}.mean"], tensors[f"{prefix}.scale"], tensors[f"{prefix}.mask"])
