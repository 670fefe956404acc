"""The on-disk container of trained models: named float tensors plus JSON metadata, in one torch file
that loads with `torch.load(weights_only=True)` (no arbitrary unpickling).

Reading is strict: a file that is not exactly what `write_model_file` writes (another container, pickled
objects, other payload keys, metadata that is not a JSON object, a tensor that is not float32 and finite,
or, checked by the model classes through `ModelFileCheck`, tensors of other names or shapes) raises one
`InputError` line naming the file and the problem. Torch's own error text is never shown: it is long, and
it recommends an unsafe load.
"""

from __future__ import annotations

import io
import json
import math
from pathlib import Path
from typing import Any, NamedTuple

import torch

from baselines.networks import MLP
from tasks.errors import InputError
from tasks.integrity import write_atomic
from tasks.layout import Layout

FORMAT = "ccil_bench.model"
FORMAT_VERSION = 1
_PAYLOAD_KEYS = {"format", "format_version", "kind", "meta", "tensors"}
_ZIP_MAGIC = b"PK\x03\x04"  # torch.save's container since torch 1.6


def write_model_file(path: str | Path, kind: str, tensors: dict[str, torch.Tensor], meta: dict[str, Any]) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {"format": FORMAT, "format_version": FORMAT_VERSION, "kind": kind, "meta": json.dumps(meta),
               "tensors": {name: t.detach().contiguous().clone() for name, t in tensors.items()}}
    # Serialised in memory: torch names the zip's inner folder after the file it writes, so writing
    # straight to a temporary name would put that name (a pid, say) into the bytes.
    buffer = io.BytesIO()
    torch.save(payload, buffer)
    return write_atomic(path, buffer.getvalue())  # a reader never sees half a file


def read_model_file(path: str | Path, kind: str) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """The tensors and metadata of a model file of this kind; InputError (one line) for anything else."""
    path = Path(path)
    check = ModelFileCheck(path, kind)
    if not path.is_file():
        raise check.error("does not exist")
    try:
        with path.open("rb") as f:
            head = f.read(len(_ZIP_MAGIC))
    except OSError as exc:
        raise check.error(f"unreadable ({exc.strerror or exc})") from None
    if head != _ZIP_MAGIC:
        raise check.error("not a ccil-bench model file (not a torch zip archive)")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception:  # damaged, or it holds objects weights_only refuses (never unpickled here)
        raise check.error("not a ccil-bench model file (damaged, or it holds objects other than tensors and "
                          "plain data, which are refused without being loaded)") from None
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise check.error("not a ccil-bench model file (no ccil_bench.model payload)")
    if set(payload) != _PAYLOAD_KEYS:
        raise check.error(f"payload keys {sorted(map(str, payload))}; expected {sorted(_PAYLOAD_KEYS)}")
    if payload["format_version"] != FORMAT_VERSION:
        raise check.error(f"format version {payload['format_version']!r}; this code reads {FORMAT_VERSION}")
    if payload["kind"] != kind:
        raise check.error(f"holds a {payload['kind']!r}, not a {kind!r}")
    try:
        meta = json.loads(payload["meta"]) if isinstance(payload["meta"], str) else None
    except ValueError:
        meta = None
    if not isinstance(meta, dict):
        raise check.error("its metadata is not a JSON object")
    tensors = payload["tensors"]
    if not isinstance(tensors, dict) or not all(isinstance(k, str) for k in tensors):
        raise check.error("its tensors are not a table of named tensors")
    for name, tensor in tensors.items():
        if not isinstance(tensor, torch.Tensor) or tensor.dtype != torch.float32:
            raise check.error(f"tensor {name!r} is not a float32 tensor")
        if not torch.isfinite(tensor).all():
            raise check.error(f"tensor {name!r} holds NaN or infinite values")
    return tensors, meta


class ModelFileCheck:
    """The kind-specific checks of a model file's contents, each failing with one line naming the file."""

    def __init__(self, path: str | Path, kind: str):
        self.path, self.kind = Path(path), kind

    def error(self, problem: str) -> InputError:
        return InputError(f"{self.kind} file {self.path}: {problem}")

    def meta(self, meta: dict[str, Any], key: str, types: type | tuple[type, ...], allowed: str) -> Any:
        value = meta.get(key)
        wrong_bool = isinstance(value, bool) and bool not in _as_tuple(types)  # True is an int in Python
        if key not in meta or wrong_bool or not isinstance(value, types):
            raise self.error(f"metadata {key!r} is {value!r}; expected {allowed}")
        return value

    def layout(self, meta: dict[str, Any], key: str) -> Layout:
        text = self.meta(meta, key, str, "a layout (JSON list of [name, size, kind])")
        try:
            layout = Layout.from_json(text)
        except (ValueError, TypeError, KeyError) as exc:
            raise self.error(f"metadata {key!r} is not a layout ({exc})") from None
        if layout.dim < 1 or any(p.size < 1 for p in layout.parts):
            raise self.error(f"metadata {key!r} is not a layout (empty parts)")
        return layout

    def net_sizes(self, meta: dict[str, Any], inputs: int, outputs: int) -> list[int]:
        sizes = self.meta(meta, "net_sizes", list, "a list of layer widths")
        if len(sizes) < 2 or not all(isinstance(s, int) and not isinstance(s, bool) and s > 0 for s in sizes):
            raise self.error(f"metadata 'net_sizes' is {sizes!r}; expected two or more positive integers")
        if (sizes[0], sizes[-1]) != (inputs, outputs):
            raise self.error(f"network {sizes[0]} -> {sizes[-1]} does not match its layouts ({inputs} -> {outputs})")
        return sizes

    def number(self, meta: dict[str, Any], key: str, low: float = -math.inf, inf_ok: bool = False) -> float:
        value = meta.get(key)
        if inf_ok and value == "inf":
            return math.inf
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value) or value < low:
            allowed = f"a finite number >= {low}" + (' or "inf"' if inf_ok else "")
            raise self.error(f"metadata {key!r} is {value!r}; expected {allowed}")
        return float(value)

    def tensors(self, tensors: dict[str, torch.Tensor], shapes: dict[str, tuple[int, ...]]) -> None:
        """Exactly these tensor names, each of its shape."""
        missing, extra = sorted(set(shapes) - set(tensors)), sorted(set(tensors) - set(shapes))
        if missing or extra:
            what = "; ".join(filter(None, (missing and f"missing tensors {missing}", extra and f"unexpected tensors {extra}")))
            raise self.error(what)
        for name, shape in shapes.items():
            if tuple(tensors[name].shape) != shape:
                raise self.error(f"tensor {name!r} has shape {list(tensors[name].shape)}, expected {list(shape)}")

    def normalizer(self, tensors: dict[str, torch.Tensor], prefix: str) -> None:
        """What Normalizer writes: scale > 0, mask of 0/1 (shapes are checked by `tensors`)."""
        if not (tensors[f"{prefix}.scale"] > 0).all():
            raise self.error(f"tensor '{prefix}.scale' holds values <= 0")
        mask = tensors[f"{prefix}.mask"]
        if not ((mask == 0) | (mask == 1)).all():
            raise self.error(f"tensor '{prefix}.mask' holds values other than 0 and 1")


def mlp_shapes(sizes: list[int]) -> dict[str, tuple[int, ...]]:
    """The tensor names and shapes of an MLP of these layer widths (as the model classes save it)."""
    shapes: dict[str, tuple[int, ...]] = {}
    for i, (fan_in, fan_out) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
        shapes[f"net.w{i}"] = (fan_out, fan_in)
        shapes[f"net.b{i}"] = (fan_out,)
    return shapes


class MLPModelFile(NamedTuple):
    """A model file around an MLP, its layouts read and checked (`read_mlp_model`)."""

    tensors: dict[str, torch.Tensor]
    meta: dict[str, Any]
    check: ModelFileCheck
    obs_layout: Layout
    act_layout: Layout


def write_mlp_model(path: str | Path, kind: str, net: MLP, tensors: dict[str, torch.Tensor], meta: dict[str, Any],
                    obs_layout: Layout, act_layout: Layout, **extra: Any) -> Path:
    """A model file of a model class around an MLP: its weights and biases (`mlp_shapes`' names), then
    `tensors`; metadata `meta`, then the layouts (JSON), the network's sizes and `extra`. The order is kept
    because the metadata's JSON text is part of the file's bytes."""
    out = {f"net.w{i}": w for i, w in enumerate(net.weights)}
    out |= {f"net.b{i}": b for i, b in enumerate(net.biases)}
    meta = dict(meta, obs_layout=obs_layout.to_json(), act_layout=act_layout.to_json(), net_sizes=net.sizes,
                **extra)
    return write_model_file(path, kind, out | tensors, meta)


def read_mlp_model(path: str | Path, kind: str) -> MLPModelFile:
    """What `write_mlp_model` wrote, its layouts checked; InputError (one line) for anything else."""
    tensors, meta = read_model_file(path, kind)
    check = ModelFileCheck(path, kind)
    return MLPModelFile(tensors, meta, check, check.layout(meta, "obs_layout"), check.layout(meta, "act_layout"))


def mlp_from_tensors(sizes: list[int], tensors: dict[str, torch.Tensor]) -> MLP:
    """The frozen MLP whose weights `tensors` hold (checked against `mlp_shapes(sizes)` first)."""
    net = MLP(sizes, torch.Generator().manual_seed(0))
    with torch.no_grad():
        for i in range(net.num_layers):
            net.weights[i].copy_(tensors[f"net.w{i}"])
            net.biases[i].copy_(tensors[f"net.b{i}"])
    net.eval()
    return net


def normalizer_shapes(prefix: str, dim: int) -> dict[str, tuple[int, ...]]:
    return {f"{prefix}.{name}": (dim,) for name in ("mean", "scale", "mask")}


def _as_tuple(types: type | tuple[type, ...]) -> tuple[type, ...]:
    return types if isinstance(types, tuple) else (types,)
