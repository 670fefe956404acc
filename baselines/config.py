"""Hyperparameter dataclasses: parsing from study files / the CLI, validation, JSON round trip.

A method's config is a dataclass whose fields carry their help text in `metadata["help"]`. `from_dict`
accepts what a TOML study, a JSON file or `--set KEY=VALUE` gives (numbers, strings such as "inf" or
"256,256", lists) and raises `InputError` naming the field, the value and what is allowed.

Identity: `to_dict()` is every hyperparameter (what a run records); `identity()` is what cell ids and stage
keys hash. A hyperparameter added after results were recorded is declared `hp(..., added=True)` with a
default that keeps the old behaviour; `identity()` leaves it out while it has that default, so the ids of
every cell recorded before it existed stay the same (and so do their cached products).
"""

from __future__ import annotations

import math
import typing
from collections.abc import Callable, Mapping
from dataclasses import MISSING, dataclass, field, fields
from typing import Any, ClassVar, Self

from tasks.errors import InputError


@dataclass(frozen=True)
class Rule:
    """The values a hyperparameter allows: `ok(value)`, and `allowed` saying which in the error."""

    ok: Callable[[Any], bool]
    allowed: str


def at_least(low: int, note: str = "") -> Rule:
    """An integer >= `low`."""
    return Rule(lambda v: v >= low, f"an integer >= {low}{note}")


def finite(op: str, note: str = "") -> Rule:
    """A finite number >= 0 (`op` ">=") or > 0 (">")."""
    return Rule((lambda v: 0 <= v < math.inf) if op == ">=" else (lambda v: 0 < v < math.inf),
                f"a finite number {op} 0{note}")


def positive(note: str = "") -> Rule:
    """A number > 0, inf included (inf: no bound)."""
    return Rule(lambda v: v > 0, f"a number > 0, or inf{note}")


def unit_interval(open_top: bool = False) -> Rule:
    """A number in [0, 1], or in [0, 1) with `open_top`."""
    return Rule((lambda v: 0 <= v < 1) if open_top else (lambda v: 0 <= v <= 1),
                f"a number in [0, 1{')' if open_top else ']'}")


def one_of(choices: tuple[str, ...]) -> Rule:
    return Rule(lambda v: v in choices, f"one of {list(choices)}")


WIDTHS = Rule(lambda v: len(v) >= 1 and all(h > 0 for h in v), "one or more positive integers")  # MLP layers


def hp(default: Any, help: str, *, added: bool = False, short: str = "", check: Rule | None = None) -> Any:
    """A hyperparameter field with its documentation; `added`: left out of `identity()` at its default;
    `short`: its name in the reports' config labels (e.g. "K"; default its own); `check`: the values it allows
    (`validate` checks every field's, in field order)."""
    metadata = {"help": help, "added": added, "short": short, "check": check}
    if isinstance(default, tuple | list):
        value = tuple(default)
        return field(default_factory=lambda: value, metadata=metadata)
    return field(default=default, metadata=metadata)


@dataclass
class MethodConfig:
    """Base of every method's hyperparameters."""

    method: ClassVar[str] = "?"

    @classmethod
    def from_dict(cls, values: dict[str, Any] | None = None) -> Self:
        """The config with `values` overriding the defaults; validated."""
        values = dict(values or {})
        hints = typing.get_type_hints(cls)
        known = {f.name: f for f in fields(cls)}
        unknown = sorted(set(values) - set(known))
        if unknown:
            raise InputError(f"method {cls.method!r}: unknown hyperparameter(s) {unknown}; "
                             f"allowed: {sorted(known)}")
        kwargs = {name: _coerce(cls.method, name, hints[name], value) for name, value in values.items()}
        config = cls(**kwargs)
        config.validate()
        return config

    def to_dict(self) -> dict[str, Any]:
        """JSON-able: tuples become lists, infinities the strings "inf"/"-inf"."""
        out: dict[str, Any] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, tuple):
                value = list(value)
            elif isinstance(value, float) and math.isinf(value):
                value = "inf" if value > 0 else "-inf"
            out[f.name] = value
        return out

    def identity(self) -> dict[str, Any]:
        """`to_dict()` without the `added` hyperparameters that have their default (see the module docstring)."""
        full = self.to_dict()
        for f in fields(self):
            if f.metadata.get("added") and getattr(self, f.name) == _default(f):
                del full[f.name]
        return full

    @classmethod
    def added_defaults(cls) -> dict[str, Any]:
        """The `added` hyperparameters and their defaults: the behaviour from before each existed (a setting
        not made, e.g. train_epochs 0 = train_steps), which `identity()` leaves out."""
        return {f.name: _default(f) for f in fields(cls) if f.metadata.get("added")}

    @classmethod
    def unused(cls, values: Mapping[str, Any]) -> frozenset[str]:
        """The hyperparameters a config with these `values` (a config's, or params read back as text) does
        not read, given its other settings: a label leaves them out. Subclasses say which."""
        return frozenset()

    @classmethod
    def summary(cls) -> str:
        """The first line of the nearest docstring a config class wrote (a plugin's dataclass without one has
        its signature as `__doc__`, made by `dataclass`: not a summary)."""
        for klass in cls.__mro__:
            doc = (klass.__dict__.get("__doc__") or "").strip()
            if doc and not doc.startswith(f"{klass.__name__}("):
                return doc.splitlines()[0]
        return ""

    @classmethod
    def help(cls) -> dict[str, str]:
        """Field name -> (default) help text."""
        out = {}
        for f in fields(cls):
            out[f.name] = f"{f.metadata.get('help', '')} (default {_default(f)!r})"
        return out

    def validate(self) -> None:
        """Raise InputError on a bad value: every field's own rule (`hp(..., check=)`); subclasses extend with
        rules across fields."""
        for f in fields(self):
            rule = f.metadata.get("check")
            if rule is not None:
                self._check(f.name, rule.ok(getattr(self, f.name)), rule.allowed)

    def _check(self, name: str, ok: bool, allowed: str) -> None:
        if not ok:
            raise InputError(f"method {self.method!r}: hyperparameter {name!r} = {getattr(self, name)!r} "
                             f"is invalid; allowed: {allowed}")


def _default(f: Any) -> Any:
    return f.default if f.default is not MISSING else f.default_factory()


def _coerce(method: str, name: str, kind: Any, value: Any) -> Any:
    def bad(allowed: str) -> InputError:
        return InputError(f"method {method!r}: hyperparameter {name!r} = {value!r} is invalid; "
                          f"allowed: {allowed}")

    if kind is bool:
        if isinstance(value, bool):
            return value
        if isinstance(value, str) and value.lower() in ("true", "false", "1", "0"):
            return value.lower() in ("true", "1")
        raise bad("true or false")
    if kind is int:
        if isinstance(value, bool):
            raise bad("an integer")
        if isinstance(value, int):
            return value
        if isinstance(value, float) and value.is_integer():
            return int(value)
        if isinstance(value, str):
            try:
                return int(value)
            except ValueError:
                pass
        raise bad("an integer")
    if kind is float:
        if isinstance(value, bool):
            raise bad("a number")
        if isinstance(value, int | float):
            value_f = float(value)
        elif isinstance(value, str):
            try:
                value_f = float(value)
            except ValueError:
                raise bad("a number (or 'inf')") from None
        else:
            raise bad("a number (or 'inf')")
        if math.isnan(value_f):
            raise bad("a number, not NaN")
        return value_f
    if kind is str:
        if isinstance(value, str):
            return value
        raise bad("a string")
    if typing.get_origin(kind) is tuple:  # tuple[int, ...]
        items = value.strip().strip("[]()").split(",") if isinstance(value, str) else value
        if not isinstance(items, list | tuple):
            raise bad("a list of positive integers, e.g. [256, 256] or '256,256'")
        try:
            return tuple(_coerce(method, name, int, item.strip() if isinstance(item, str) else item)
                         for item in items)
        except InputError:
            raise bad("a list of positive integers, e.g. [256, 256] or '256,256'") from None
    raise TypeError(f"config field {name!r}: unsupported type {kind!r}")  # a bug in a config class


ACTION_HEADS = ("linear", "tanh")


@dataclass
class PolicyConfig(MethodConfig):
    """What BC, NoiseBC and CCIL share: the policy network and its training."""

    hidden_sizes: tuple[int, ...] = hp((256, 256), "policy MLP hidden layer widths (ReLU)", check=WIDTHS)
    train_steps: int = hp(3000, "policy gradient steps, the same for every method (equal compute)", check=at_least(1))
    train_epochs: int = hp(0, "policy epochs instead of train_steps when > 0: shuffled passes over the training "
                              "rows in full minibatches without replacement (d3rlpy's schedule, the CCIL reference's: "
                              "a method with more rows, CCIL with its labels, takes more steps); 0 = train_steps",
                           added=True, check=at_least(0, " (0: train_steps)"))
    expert_epochs: float = hp(0.0, "when > 0, the policy's steps are round(expert_epochs x expert rows / "
                                   "batch_size), minibatches sampled as with train_steps: a length in epochs of "
                                   "the expert transitions alone, so every method takes the same steps on the same "
                                   "demos (CCIL's labels and NoiseBC's noise add none); 0 = train_steps",
                               added=True, check=finite(">=", " (0: train_steps)"))
    holdout_fraction: float = hp(0.0, "fraction of the demos held out of policy training (whole demos, drawn "
                                      "from the training seed; CCIL's labels of a held-out demo are dropped): "
                                      "their loss is recorded along the loss curve; 0 = train on every demo",
                                 added=True, check=unit_interval(open_top=True))
    batch_size: int = hp(512, "policy minibatch size (sampled with replacement; without, per epoch)", check=at_least(1))
    lr: float = hp(1e-3, "policy Adam learning rate", check=finite(">"))
    weight_decay: float = hp(0.0, "policy Adam weight decay", check=finite(">="))
    position_weight: float = hp(10.0, "pose loss weight of squared position error (normalised coordinates)", check=finite(">="))
    rotation_weight: float = hp(1.0, "pose loss weight of the squared rotation angle (radians)", check=finite(">="))
    opening_weight: float = hp(10.0, "pose loss weight of squared opening error (normalised coordinates)", check=finite(">="))
    action_head: str = hp("linear", "policy output: 'linear' (actions standardised, unbounded) or 'tanh' "
                          "(actions min-max scaled to [-1, 1] from the data, tanh output: never leaves the "
                          "demonstrated range; the CCIL reference's and d3rlpy's)", check=one_of(ACTION_HEADS))

    def validate(self) -> None:
        super().validate()
        self._check("expert_epochs", not (self.expert_epochs and self.train_epochs),
                    "0 when train_epochs is set (one schedule at a time)")

    def policy_steps(self, rows: int, expert_rows: int | None = None) -> int:
        """The policy's optimizer steps on `rows` training rows (expert rows plus any labels), of which
        `expert_rows` (default: all) are the expert's."""
        from baselines.training import schedule_steps

        if self.expert_epochs > 0:
            return max(1, round(self.expert_epochs * (rows if expert_rows is None else expert_rows) / self.batch_size))
        return schedule_steps(rows, self.batch_size, self.train_steps, self.train_epochs)
