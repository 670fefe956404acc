"""The study file's schema: every table and field of a study TOML declared once, as pydantic models.

`study_model()` builds the models from the installed registries (the methods with their config classes and
stages, the data sources), so a plugin's method is a field of `[hyperparameters]` and `[grid]`, and a value of
`methods` and `kind`, with no edit here. The models check the file's form (fields, types, ranges, names
matched whole, lists non-empty and without repeats); what needs the registries' objects (a task's dataset, a
method's values by its config class's rules, policies, the evaluation noise) is checked where the study is
expanded (`benchmark.study.design`). `problem` turns pydantic's first error into the project's words (the
field's path, the bad value, what is allowed); `json_schema` is the same models as a JSON Schema, which
editors use for completion and checking (`python -m benchmark schema`, docs/studies.md).

The `[analysis]` table (benchmark.study.analysis) and `[protocol] sequential` (benchmark.study.comparison)
are tables here, checked field by field by their own modules.
"""

import dataclasses
import functools
import json
import re
import typing
from collections.abc import Mapping, Sequence
from typing import Annotated, Any, Literal

from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    PlainValidator,
    ValidationError,
    WithJsonSchema,
    create_model,
)
from pydantic.json_schema import GenerateJsonSchema
from pydantic_core import PydanticCustomError

from benchmark import names
from benchmark.study.analysis import DEFAULT_REFERENCE

PER_SEED = "per_seed"  # data_seed / eval_seed: each training seed on its own dataset / evaluation draw
VERSION_RE = re.compile(r"[0-9]+\.[0-9]+\.[0-9]+")
NOT_A_LIST = "must be a list, got {value}"
EMPTY_LIST = "empty list; give at least one value"
REPEATED = "repeated values in {value}"
UNKNOWN_FIELD = "unknown field; allowed: {allowed}"
_OURS = ("choice", "pattern", "repeated", "unknown_field", "table", "list")  # errors raised here: their words
_FIRST = ("extra_forbidden", "unknown_field")  # an unknown field is said first: a typo explains what follows


def _error(kind: str, template: str, value: Any, **ctx: str) -> PydanticCustomError:
    """An error of this module's (`_OURS`), in its final words; `field`: a key inside a table left to its method."""
    return PydanticCustomError(kind, template, {"value": repr(value), **ctx})


def _repeats(values: list[Any]) -> bool:
    return len({json.dumps(v, sort_keys=True, default=str) for v in values}) != len(values)


def _distinct(values: list[Any]) -> list[Any]:
    if _repeats(values):
        raise _error("repeated", REPEATED, values)
    return values


def _values(item: Any) -> Any:
    """A non-empty list of distinct values."""
    return Annotated[list[item], Field(min_length=1, json_schema_extra={"uniqueItems": True}), AfterValidator(_distinct)]


def _matching(pattern: re.Pattern[str], rule: str) -> Any:
    """A string matched whole by `pattern` (a trailing newline too is refused)."""
    def check(value: str) -> str:
        if not pattern.fullmatch(value):
            raise _error("pattern", "got {value}; allowed: {rule}", value, rule=rule)
        return value

    return Annotated[str, AfterValidator(check), WithJsonSchema({"type": "string", "pattern": f"^{pattern.pattern}$"})]


def _choice(allowed: Sequence[str]) -> Any:
    """One of `allowed` (names from a registry: no Literal, so the message lists them as the project does)."""
    allowed = list(allowed)

    def check(value: str) -> str:
        if value not in allowed:
            raise _error("choice", "unknown value {value}; allowed: {allowed}", value, allowed=", ".join(allowed))
        return value

    return Annotated[str, AfterValidator(check), WithJsonSchema({"type": "string", "enum": allowed})]


PlainName = _matching(names.PLAIN_NAME, names.PLAIN_NAME_RULE)
Seed = Annotated[int, Field(ge=0)] | Literal[PER_SEED]


class _Table(BaseModel):
    """A TOML table: only its declared fields, values of their TOML type (no conversion)."""

    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)


SHA256 = re.compile(r"[0-9a-f]{64}")


class PolicyFile(_Table):
    """A policy from elsewhere that loads a file (`factory(task, path)`). The cell id holds the file's SHA-256,
    not its path: a record keeps its ids where the file is not, and another file is another cell."""

    policy: str = Field(description="an installed policy's name (entry points ccil_bench.policies) or "
                        "module:factory of a module the command line allows; factory(task, path) -> Policy")
    file: str = Field(description="the file the factory loads (a path relative to the working directory)")
    sha256: _matching(SHA256, "64 lowercase hex digits: the file's SHA-256 (sha256sum FILE)") = Field(
        description="the file's SHA-256, checked before any work")


def given(table: BaseModel) -> dict[str, Any]:
    """The fields the file gives (not their defaults), in the schema's order."""
    return {k: getattr(table, k) for k in type(table).model_fields if k in table.model_fields_set}


@dataclasses.dataclass(frozen=True)
class _MethodEntry:
    name: str
    config_cls: type
    stages: tuple[str, ...]


def _hyperparameter(f: dataclasses.Field, kind: Any, default: Any) -> dict[str, Any]:
    """One hyperparameter's JSON Schema: its type, default and help (the values `MethodConfig.from_dict` takes:
    a number or a string such as "inf"; a list of integers or "256,256")."""
    types = {bool: {"type": "boolean"}, int: {"type": "integer"}, float: {"type": ["number", "string"]},
             str: {"type": "string"}}
    out = dict(types.get(kind) or {"type": ["array", "string"], "items": {"type": "integer"}})
    rule = f.metadata.get("check")
    out["description"] = f.metadata.get("help", "") + (f" (allowed: {rule.allowed})" if rule is not None else "")
    out["default"] = default
    return out


def _method_table(method: _MethodEntry, grid: bool) -> Any:
    """A method's `[hyperparameters.M]` or `[grid.M]` table: its fields by name (their values are checked by the
    method's config class when the study is expanded); in a grid every value is a non-empty list."""
    fields = dataclasses.fields(method.config_cls)
    allowed = [f.name for f in fields]

    def check(value: Any) -> dict[str, Any]:
        if not isinstance(value, dict):
            raise _error("table", "must be a table, got {value}", value)
        for key, values in value.items():
            if key not in allowed:
                raise _error("unknown_field", UNKNOWN_FIELD, values, field=key, allowed=", ".join(allowed))
            if grid and not isinstance(values, list):
                raise _error("list", NOT_A_LIST, values, field=key)
            if grid and not values:
                raise _error("list", EMPTY_LIST, values, field=key)
            if grid and _repeats(values):
                raise _error("repeated", REPEATED, values, field=key)
        return value

    hints = typing.get_type_hints(method.config_cls)
    defaults = method.config_cls.from_dict({}).to_dict()
    properties = {f.name: _hyperparameter(f, hints[f.name], defaults[f.name]) for f in fields}
    if grid:
        properties = {k: {"type": "array", "minItems": 1, "uniqueItems": True, "description": p["description"],
                          "items": {key: v for key, v in p.items() if key not in ("description", "default")}}
                      for k, p in properties.items()}
    schema = {"type": "object", "properties": properties, "additionalProperties": False}
    return Annotated[dict[str, Any], PlainValidator(check), WithJsonSchema(schema)]


def _method_tables(methods: Sequence[_MethodEntry], grid: bool) -> type[_Table]:
    what = "swept hyperparameters: every value a non-empty list" if grid else "fixed hyperparameters"
    fields: dict[str, Any] = {
        m.name: (_method_table(m, grid), Field(default_factory=dict, description=f"{m.name}: {what}; "
                                               f"{m.config_cls.summary()}"))
        for m in methods}
    return create_model("Grid" if grid else "Hyperparameters", __base__=_Table, __doc__=f"method -> {what}",
                        **fields)


@functools.cache
def _models(methods: tuple[_MethodEntry, ...], sources: tuple[str, ...], noises: tuple[str, ...]) -> type[_Table]:
    method_names = [m.name for m in methods]
    kinds = [names.CELL_KIND_AGENT, *sorted({s for m in methods for s in m.stages})]
    Hyperparameters, Grid = _method_tables(methods, grid=False), _method_tables(methods, grid=True)
    Method = _choice(method_names)

    class Data(_Table):
        """`[data]`: a fixed data file instead of the expert (its path from `--data`, then $path_env, then path)."""

        source: _choice(sources) = Field("expert", description="the data source: expert (default) or a file "
                                         "source (`python -m benchmark list` names them)")
        path: str = Field("", description="the data file (a Minari dataset directory or id), relative to the "
                                          "current directory")
        path_env: str = Field("", description="an environment variable that holds the path (used when `run "
                                              "--data` is not given)")
        where: str = Field("", description="free text: where to get the file, said when it is missing")

    class Protocol(_Table):
        """`[protocol]`: how every cell is evaluated."""

        video_trials: int = Field(2, ge=0, le=48, description="int in 0..48: trials in each cell's rollout video")
        eval_noise: _choice(noises) = Field("none", description="the evaluation noise: none (default) or mix "
                                                                "(tasks.eval_noise)")
        eval_noise_size: float = Field(0.0, description="its size n in (0, 1] (mix: o * (1 - n) + n * a sample of "
                                                        "the space)")
        sequential: dict[str, Any] | None = Field(None, description="table: test, alpha, power, max_pairs, effect, "
                                                  "alternative, order_seed: each agent against its reference decided "
                                                  "sequentially (docs/sequential.md)")
        eval_episodes: int | None = Field(None, ge=1, description="int >= 1: episodes per agent, for tasks whose "
                                          "plan is a list of episodes (the gym family: default 10); an "
                                          "experiment's eval_episodes overrides it")

    class Experiment(_Table):
        """`[[experiment]]`: one block; it expands to a product of cells."""

        name: PlainName = Field(description="the experiment's name (unique in the study)")
        kind: _choice(kinds) = Field(names.CELL_KIND_AGENT, description="'agent' or the name of a method stage "
                                     "(e.g. 'dynamics')")
        tasks: _values(str) = Field(description="non-empty list of task names")
        methods: _values(Method) | None = Field(None, description="non-empty list of method names (a stage "
                                                    "experiment: default every method with that stage)")
        num_demos: _values(Annotated[int, Field(ge=1)]) | None = Field(
            None, description="non-empty list of ints >= 1")
        seeds: _values(Annotated[int, Field(ge=0)]) | None = Field(
            None, description="non-empty list of training seeds (ints >= 0)")
        policies: _values(str | PolicyFile) | None = Field(
            None, description="non-empty list of policies from elsewhere, each evaluated on every task beside the "
            "trained agents: an installed policy's name (entry points ccil_bench.policies) or module:factory of a "
            "module the command line allows (--allow-policy-module; factory(task) returns a tasks.policy.Policy), "
            "or a table {policy, file, sha256} for one that loads a file")
        hyperparameters: Hyperparameters = Field(default_factory=Hyperparameters,
                                                 description="method -> its fixed hyperparameters")
        grid: Grid = Field(default_factory=Grid, description="method -> hyperparameter -> non-empty list")
        eval_episodes: int | None = Field(None, ge=1, description="int >= 1: episodes per agent of this "
                                          "experiment's tasks (tasks whose plan is a list of episodes, the gym "
                                          "family); default [protocol] eval_episodes, else the task's own")
        mujoco: _matching(VERSION_RE, "a version X.Y.Z") | None = Field(
            None, description="the MuJoCo version X.Y.Z its agents are evaluated in, where not the project's own "
            "(its cells run only where that version is installed, e.g. `tox -e mujoco2`: 2.3.7)")

    class Study(_Table):
        """A study file (docs/studies.md): what to train and evaluate, and the claims fixed before the run."""

        model_config = ConfigDict(title="ccil-bench study")

        name: PlainName = Field(description="the study's name (the MLflow experiment), letters, digits, '_', '-'")
        description: str = Field("", description="free text")
        data_seed: Seed = Field(0, description=f"int >= 0: the dataset every cell cuts its demos from, or "
                                               f"{PER_SEED!r}: seed r on dataset r")
        reference: Method = Field(DEFAULT_REFERENCE, description="the method the others are paired with and "
                                                                 "compared to (default 'bc')")
        analysis: dict[str, Any] | None = Field(None, description="table: the primary claims, [[analysis.claim]] "
                                                "(benchmark/study/analysis.py)")
        eval_seed: Seed = Field(0, description=f"int >= 0: the protocol's trial noise, shared by all cells, or "
                                               f"{PER_SEED!r}: seed r on evaluation seed r")
        protocol: Protocol = Field(default_factory=Protocol, description="table: video_trials, "
                                        "eval_noise, eval_noise_size, sequential, eval_episodes")
        data: Data = Field(default_factory=Data, description="table: source, path, path_env, where (a fixed data "
                                                             "file instead of the expert)")
        hyperparameters: Hyperparameters = Field(default_factory=Hyperparameters,
                                                 description="table of method -> table of fixed hyperparameters")
        grid: Grid = Field(default_factory=Grid,
                           description="table of method -> table of hyperparameter -> non-empty list")
        experiment: list[Experiment] = Field(min_length=1, description="one or more [[experiment]] blocks")

    return Study


def study_model() -> type[_Table]:
    """The study file's model, from the installed methods and data sources."""
    # Imported here: the registries import torch and mujoco, which `benchmark list --help` need not pay for.
    from baselines.registry import METHODS, get_method
    from tasks.eval_noise import EVAL_NOISES
    from tasks.sources import source_names

    entries = tuple(_MethodEntry(name, get_method(name).config_cls, tuple(s.name for s in get_method(name).stages))
                    for name in METHODS)
    return _models(entries, tuple(source_names()), EVAL_NOISES)


class _TomlSchema(GenerateJsonSchema):
    """TOML has no null: a field the file may leave out is just not required. A single literal is an `enum`,
    not a `const`: taplo (Even Better TOML) reads JSON Schema draft 4."""

    def literal_schema(self, schema: Any) -> dict[str, Any]:
        out = super().literal_schema(schema)
        if "const" in out:
            out["enum"] = [out.pop("const")]
        return out

    def nullable_schema(self, schema: Any) -> dict[str, Any]:
        return self.generate_inner(schema["schema"])

    def default_schema(self, schema: Any) -> dict[str, Any]:
        out = super().default_schema(schema)
        if out.get("default", 0) is None:
            del out["default"]
        return out


def json_schema() -> dict[str, Any]:
    """The study file's JSON Schema (draft 2020-12), method hyperparameters included."""
    return {"$schema": "https://json-schema.org/draft/2020-12/schema",
            **study_model().model_json_schema(schema_generator=_TomlSchema)}


def problem(error: ValidationError, raw: Mapping[str, Any]) -> tuple[str, str]:
    """(where, message) of a validation error's first problem, in the project's words: where is the field's
    path (an experiment by its name once it has a valid one, `experiment 'a'.seeds`, else `experiment[2]`)."""
    errors = error.errors(include_url=False)
    first = next((e for e in errors if e["type"] in _FIRST), errors[0])
    model: type[BaseModel] | None = study_model()
    info, path = None, []
    loc = first["loc"]
    for i, part in enumerate(loc):
        if isinstance(part, int):
            if path == ["experiment"]:
                exp = raw["experiment"][part]
                named = isinstance(exp, dict) and names.is_plain_name(exp.get("name")) and loc[i + 1:] != ("name",)
                path[-1] = f"experiment {exp['name']!r}" if named else f"experiment[{part}]"
            continue
        if model is None or part not in model.model_fields:
            if i == len(loc) - 1 and first["type"] == "extra_forbidden":
                path.append(part)
            continue  # a union's branch, or inside a table this schema leaves to its own module
        info = model.model_fields[part]
        path.append(part)
        model = _model_in(info.annotation)
    ctx = first.get("ctx") or {}
    if "field" in ctx:
        path.append(ctx["field"])
    where = ".".join(path)
    kind, value = first["type"], first["input"]
    description = info.description if info is not None else ""
    if kind == "extra_forbidden":
        return where, UNKNOWN_FIELD.format(allowed=", ".join(model.model_fields))  # the table the field is in
    if kind == "missing":
        return where, f"missing; {description}"
    if kind in ("model_type", "dict_type"):
        return where, f"must be a table, got {value!r}"
    if kind == "list_type":
        return where, NOT_A_LIST.format(value=repr(value))
    if kind == "too_short":
        return where, EMPTY_LIST
    if kind in _OURS:
        return where, first["msg"]
    return where, f"got {value!r}; allowed: {description}"


def _model_in(annotation: Any) -> type[BaseModel] | None:
    """The model a field's values are (itself, or inside a list or an optional)."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    for arg in typing.get_args(annotation):
        found = _model_in(arg)
        if found is not None:
            return found
    return None

