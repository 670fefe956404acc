"""The on-disk container of trained models: named float tensors plus JSON metadata, in one torch file
that loads with `torch.load(weights_only=True)` (no arbitrary unpickling)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch

from tasks.errors import InputError

FORMAT = "ccil_bench.model"
FORMAT_VERSION = 1


def write_model_file(path: str | Path, kind: str, tensors: dict[str, torch.Tensor], meta: dict[str, Any]) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {"format": FORMAT, "format_version": FORMAT_VERSION, "kind": kind, "meta": json.dumps(meta),
               "tensors": {name: t.detach().contiguous().clone() for name, t in tensors.items()}}
    tmp = path.with_name(path.name + ".tmp")
    torch.save(payload, tmp)
    tmp.replace(path)  # atomic: a reader never sees half a file
    return path


def read_model_file(path: str | Path, kind: str) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    path = Path(path)
    if not path.is_file():
        raise InputError(f"model file {str(path)!r} does not exist")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # not a torch file, or one holding objects (refused by weights_only)
        raise InputError(f"model file {str(path)!r} is not a ccil-bench model file: {exc}") from None
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise InputError(f"model file {str(path)!r} is not a ccil-bench model file")
    if payload.get("format_version") != FORMAT_VERSION:
        raise InputError(f"model file {str(path)!r}: format version {payload.get('format_version')!r}, "
                         f"this code reads {FORMAT_VERSION}")
    if payload.get("kind") != kind:
        raise InputError(f"model file {str(path)!r} holds a {payload.get('kind')!r}, not a {kind!r}")
    return payload["tensors"], json.loads(payload["meta"])
