"""Run configuration: pydantic models, TOML files, ``--set`` overrides, plant defaults.

A run config has six sections. ``run`` and ``method`` are the core's; ``plant``,
``forward``, ``inverse`` and ``explorer`` each name a plugin (``name = "..."``) and carry
that plugin's own options, validated by the plugin's nested ``Config`` model::

    [run]      budget = 300, seed = 0, device = "cpu", out = "runs/x.h5"
    [method]   beta = "auto", c = 0.02, eta = 1e-5, epochs = 30, ...
    [plant]    name = "planar-arm"
    [forward]  name = "krr", length_scale = "auto"
    [inverse]  name = "mlp", width = 64
    [explorer] name = "expansion"

Precedence, lowest first: model defaults < the plant's ``method_defaults`` < the TOML
file < ``--set section.key=value`` < explicit CLI options. The resolved config (every
field filled) is stored in the run file, so a run can be repeated from it alone.
"""

from __future__ import annotations

import copy
import tomllib
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from aiml.errors import UsageError

PLUGIN_SECTIONS = ("plant", "forward", "inverse", "explorer")
SECTIONS = ("run", "method", *PLUGIN_SECTIONS)
FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]
DEFAULT_PLUGINS = {"plant": "planar-arm", "forward": "krr", "inverse": "mlp", "explorer": "expansion"}


#: Key of a field's ``json_schema_extra``: the value that reproduces the runs made before the field existed.
OLDER_RUNS_KEY = "value_in_older_runs"


def older_runs(value: Any) -> dict[str, Any]:
    """``json_schema_extra`` of a field added with a default that changes results: the value older runs had.

    A stored config that lacks the field (a run file made by an aiml or plugin from before it)
    resolves to ``value`` instead of the default, so ``aiml resume`` and ``aiml sweep`` go on with
    such a run as it was made, and a sweep whose plan has the new default calls it a different
    config instead of mixing the two in one run. New runs get the default. A field added *off* by
    default needs none of this: its default is what older runs did. Example:
    ``Field(True, description=..., json_schema_extra=older_runs(False))``. The same holds for a field
    whose default changes later: runs made since the field existed store their value, so only the
    runs from before it need the old default declared here.
    """
    return {OLDER_RUNS_KEY: value}


def with_older_runs_values(model: type[BaseModel], data: dict[str, Any]) -> dict[str, Any]:
    """``data`` (a stored section) with each absent field of ``model`` that declares :func:`older_runs` filled in."""
    filled = dict(data)
    for name, info in model.model_fields.items():
        extra = info.json_schema_extra
        if name not in filled and isinstance(extra, dict) and OLDER_RUNS_KEY in extra:
            filled[name] = extra[OLDER_RUNS_KEY]
    return filled


class StrictModel(BaseModel):
    """Base for every config model: unknown keys are errors, assignments are validated."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True)


class BoxConfig(StrictModel):
    low: list[FiniteFloat] = Field(min_length=1, description="lower corner, in the plant's x units")
    high: list[FiniteFloat] = Field(min_length=1, description="upper corner, in the plant's x units")

    @model_validator(mode="after")
    def _ordered(self) -> BoxConfig:
        if len(self.low) != len(self.high):
            raise ValueError(f"low has {len(self.low)} values, high {len(self.high)}; give one per x dimension")
        if any(lo >= hi for lo, hi in zip(self.low, self.high, strict=True)):
            raise ValueError(f"needs low < high in every dimension (got low={self.low}, high={self.high})")
        return self


class RunSection(StrictModel):
    """How long, how seeded, where to: the run as a whole."""

    budget: int = Field(300, ge=1, le=1_000_000, description="total number of data points to collect (count)")
    seed: int = Field(0, ge=0, le=2**63 - 1, description="seed of every random generator of the run")
    device: str = Field("cpu", description="torch device for the learner: 'cpu', 'cuda' or 'cuda:N'")
    out: str | None = Field(None, description="run file path (.h5); default runs/<plant>-<time>.h5")
    snapshot_every: int = Field(100, ge=1, description="keep the learner state of every k-th point for reports (count)")
    torch_threads: int | None = Field(None, ge=1, le=256, description="torch intra-op threads (default: torch's)")
    batch: int = Field(
        1,
        ge=1,
        le=1024,
        description="experiments per learner iteration, q (count): the explorer proposes q targets (greedy, each "
        "counting the earlier ones as data for the fill distance), the plant measures them together "
        "(apply_batch: parallel on sim-arm's workers), the learner then trains once; 1 = the thesis's loop. "
        "u0 is alone, and batches end at multiples of snapshot_every and eval_every",
    )
    eval_every: int = Field(
        0,
        ge=0,
        description="evaluate the current inverse on the plant every k points, held out from the data "
        "(0: never); the learning curve of thesis 6.15 (count)",
    )
    eval_targets: str | None = Field(
        None,
        description="targets of the evaluation during learning and the default of `aiml evaluate`/`report`: "
        "a plant target set (e.g. grid137) or a (K, d) file; default: the plant's first target set",
    )

    @field_validator("device")
    @classmethod
    def _device(cls, value: str) -> str:
        if value != "cpu" and not value.startswith("cuda"):
            raise ValueError("must be 'cpu', 'cuda' or 'cuda:N'")
        return value


class MethodConfig(StrictModel):
    """The method's hyperparameters (thesis 6.1). Units of x are the plant's (m or rad)."""

    beta: Literal["auto"] | FiniteFloat | list[FiniteFloat] = Field(
        "auto",
        description="upper bound beta_i >= ||phi_hat_i||_H per output (5.71), x units: 'auto' = calibrated from "
        "the data by the forward model after every point (krr: leave-one-out, see bound_coverage), or one "
        "value, or one per output",
    )
    beta_explore: Literal["auto"] | FiniteFloat | list[FiniteFloat] | None = Field(
        None, description="beta used by the error estimate during exploration (robot: 1); default: beta"
    )
    bound_coverage: float = Field(
        0.95,
        gt=0.5,
        lt=1.0,
        description="method.beta = 'auto': the share (-) of held-out outcomes the error bound must cover",
    )
    bound_floor: float = Field(
        0.05,
        ge=0.0,
        le=0.5,
        description="method.beta = 'auto': largest jitter floor f_j of the bound ||beta s + f||, as a share (-) of c; "
        "chosen with beta from the data (the forward model must calibrate a floor, krr does; else set 0); "
        "0 = beta s alone",
    )
    c: FiniteFloat = Field(0.02, gt=0, description="error certainty of the reachable-set estimate X_c (5.80), x units")
    eta: FiniteFloat = Field(1e-5, ge=0, description="weight of the command regulariser l(u) = ||u||^2 in (5.81)")
    epochs: int = Field(30, ge=0, le=100_000, description="inverse-model training steps after each new point")
    n_noisy: int = Field(22, ge=1, description="bootstrap points (u0 first, then pi + antagonistic noise)")
    noise_common: float = Field(
        1 / 15, ge=0, le=1, description="sigma_1: noise common to an antagonistic pair (u units)"
    )
    noise_opposite: float = Field(1 / 30, ge=0, le=1, description="sigma_2: noise opposite within a pair (u units)")
    adaptive_noise: bool = Field(
        True,
        description="start the bootstrap noise at a quarter of sigma_1, sigma_2 and scale it by k (-) after each "
        "settled noisy row: k <- min(1, k sqrt(d_X / miss)), miss = the outcome's distance from its target (x "
        "units), so the bootstrap moves the outcome about as far as the explorer's step d_X; sigma_1, sigma_2 "
        "stay the largest noise; false = the thesis's fixed noise",
        json_schema_extra=older_runs(False),
    )
    integral_grid: int = Field(30, ge=2, le=2000, description="points per x dimension of the training grid (5.80)")
    explore_grid: int = Field(100, ge=2, le=5000, description="points per x dimension of the exploration grid")
    parameter_levels: int = Field(
        5,
        ge=2,
        le=200,
        description="points per task-parameter dimension of both grids, for an inverse with task parameters "
        "(thesis 5.6, e.g. mlp-cocontraction's p): the grids are X~ x P~; unused otherwise",
    )
    parameter_scale: Annotated[float, Field(gt=0, allow_inf_nan=False)] | Literal["auto"] = Field(
        "auto",
        description="x units per unit of a task parameter in the explorers' distances (fill distance 5.97, d_X, "
        "d_T) over (x, p); 'auto' = half the trust_radius per step between parameter_levels (grid points at "
        "the next p level near a datum lie in its trust region); unused without task parameters",
    )
    bounding_box: BoxConfig | None = Field(None, description="override of the plant's bounding box (x units)")
    trust_radius: FiniteFloat = Field(0.1, gt=0, description="d_X: trust region around the data (5.83b), x units")
    target_separation: FiniteFloat = Field(
        0.02, ge=0, description="d_T: min distance to recent targets (5.83c), x units"
    )
    target_memory: int = Field(200, ge=0, description="n_T: how many recent targets d_T applies to (count)")
    use_bound: bool = Field(True, description="keep the error-bound term sum beta^2 s^2 in (5.81); off = ablation 6.1")
    use_integral: bool = Field(True, description="train on X~_c and the data; off = data points only (ablation 6.3)")
    training_set: Literal["xc", "explorer"] = Field(
        "xc",
        description="the set the inverse is trained over (5.81): 'xc' = X~_c (5.80) and the data; 'explorer' = "
        "the explorer's own reachable-set estimate and the data (5.107; the explorer must provide one, "
        "EstimatesReachableSet, e.g. gp-classifier's X_g); X~_c is still computed and recorded",
    )
    skip_unsettled: bool = Field(True, description="keep unsettled outcomes out of the forward model's data")
    control_steps: int = Field(
        1,
        ge=0,
        le=50,
        description="Gauss-Newton steps (count) that refine pi(x) in the forward model before a command is applied "
        "for control (evaluation, maps, experiments; not in the thesis): per target the iterate with the smallest "
        "estimate (5.71) is applied, pi(x) included, so the estimate never grows; 0 = pi alone (the thesis); "
        "exploration always applies pi (aiml.method.control)",
        json_schema_extra=older_runs(0),
    )
    control_branches: int = Field(
        4,
        ge=0,
        le=64,
        description="data commands (count) whose outcomes lie nearest the target, refined like pi(x) and competing "
        "with it for control (another branch of a redundant plant's commands); 0 = pi's branch alone",
        json_schema_extra=older_runs(0),
    )
    control_in_exploration: bool | Literal["when-model-predicts"] = Field(
        False,
        description="exploration refines too (control_steps, control_branches, the iterate chosen by its residual "
        "in the forward model): the explorers' estimates (X~_c on the exploration grid, the fill-distance bound "
        "5.83) are of the refined commands, and the refined command is applied for each target (the bootstrap "
        "keeps pi + noise; the inverse is still trained on pi's own X~_c); off = the thesis's pi(x*); "
        "'when-model-predicts' = from the row on which the forward model has predicted the outcomes of the last "
        "20 target rows better (median, before each joined the data) than pi reached those targets",
        json_schema_extra=older_runs(False),
    )
    exploration_control_steps: int = Field(
        1,
        ge=0,
        le=50,
        description="with control_in_exploration: the Gauss-Newton steps of the explorers' refinement (count); "
        "fewer than control_steps because the whole exploration grid is refined after every point",
    )
    exploration_control_branches: int = Field(
        1,
        ge=0,
        le=64,
        description="with control_in_exploration: the nearest data commands the explorers' refinement starts from "
        "besides pi(x) (count)",
    )
    direct_weight: FiniteFloat = Field(
        0.0,
        ge=0,
        description="w (-): weight of a direct-inverse term added to (5.81) (not in the thesis; 0 = off): on each "
        "data row whose own command reaches it in the forward model, ||phi(u_i) - x_i|| < c, while the inverse "
        "misses it, r_i = ||phi(pi(x_i)) - x_i|| >= c, add w r_i^2 ||pi(x_i) - u_i||^2 / ||pi_0(x_i) - u_i||^2 "
        "(r_i, pi_0: at the round's start; w times the row's reach term there): pulls pi out of a local minimum "
        "of the distal-teacher objective towards a command known to work; rows are chosen afresh each round",
    )


class RunConfig(StrictModel):
    """The resolved configuration of one run."""

    run: RunSection = Field(default_factory=RunSection)
    method: MethodConfig = Field(default_factory=MethodConfig)
    plant: dict[str, Any] = Field(default_factory=lambda: {"name": DEFAULT_PLUGINS["plant"]})
    forward: dict[str, Any] = Field(default_factory=lambda: {"name": DEFAULT_PLUGINS["forward"]})
    inverse: dict[str, Any] = Field(default_factory=lambda: {"name": DEFAULT_PLUGINS["inverse"]})
    explorer: dict[str, Any] = Field(default_factory=lambda: {"name": DEFAULT_PLUGINS["explorer"]})

    def plugin_name(self, role: str) -> str:
        return str(getattr(self, role)["name"])

    def plugin_options(self, role: str) -> dict[str, Any]:
        return {k: v for k, v in getattr(self, role).items() if k != "name"}


def load_toml(path: str | Path) -> dict[str, Any]:
    """Read a config file; errors name the file and the line."""
    p = Path(path)
    if not p.exists() or p.is_dir():  # not is_file(): /dev/fd/N of a process substitution is a pipe
        raise UsageError(f"config file {str(p)!r} does not exist")
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except UnicodeDecodeError as exc:
        raise UsageError(f"config file {str(p)!r} is not a TOML text file (not UTF-8 at byte {exc.start})") from exc
    except tomllib.TOMLDecodeError as exc:
        raise UsageError(f"config file {str(p)!r} is not valid TOML: {exc}") from exc
    unknown = set(data) - set(SECTIONS)
    if unknown:
        raise UsageError(
            f"config file {str(p)!r}: unknown section(s) {sorted(unknown)}; allowed: {', '.join(SECTIONS)}"
        )
    return data


def parse_assignment(text: str) -> tuple[list[str], Any]:
    """``"method.c=0.01"`` -> (``["method", "c"]``, ``0.01``); values are TOML literals or bare strings."""
    key, sep, raw = text.partition("=")
    path = [part.strip() for part in key.strip().split(".")]
    if not sep or len(path) < 2 or not all(path):
        raise UsageError(f"--set expects section.key=value (e.g. method.c=0.01), got {text!r}")
    if path[0] not in SECTIONS:
        raise UsageError(f"--set {text!r}: unknown section {path[0]!r}; allowed: {', '.join(SECTIONS)}")
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()
    return path, value


def deep_merge(base: dict[str, Any], update: dict[str, Any]) -> dict[str, Any]:
    """A copy of ``base`` with ``update`` merged in, recursively for nested tables."""
    out = copy.deepcopy(base)
    for key, value in update.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = deep_merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def set_path(tree: dict[str, Any], path: list[str], value: Any) -> None:
    node = tree
    for part in path[:-1]:
        node = node.setdefault(part, {})
        if not isinstance(node, dict):
            raise UsageError(f"cannot set {'.'.join(path)}: {part} is not a table")
    node[path[-1]] = value


def _is_union_tag(part: object) -> bool:
    """Whether a location part names a member of a union type (``float``, ``list[float]``, ...), not a field."""
    return isinstance(part, str) and (part in _UNION_TAGS or any(ch in part for ch in "[]'-"))


_UNION_TAGS = {"float", "int", "str", "bool", "list", "dict", "none", "tuple"}


def format_validation_error(exc: ValidationError, prefix: str = "") -> str:
    """One clause per field, naming it by its dotted path; a union's alternatives joined by "or"."""
    fields: dict[str, tuple[list[str], object]] = {}
    for err in exc.errors():
        parts = [str(p) for p in (prefix, *err["loc"]) if p != "" and not _is_union_tag(p)]
        where = ".".join(parts)
        messages, _ = fields.setdefault(where, ([], err.get("input")))
        message = err["msg"].removeprefix("Value error, ")
        if message not in messages:
            messages.append(message)
    clauses = []
    for where, (messages, got) in fields.items():
        shown = "" if isinstance(got, dict) else f" (got {got!r})"
        clauses.append(f"{where}: {' or '.join(messages)}{shown}")
    return "; ".join(clauses)
