"""A sweep spec: a base config and axes, expanded to the cartesian product of named runs.

::

    [sweep]
    name = "planar-sweep"         # the sweep folder's default name (default: the spec's file name)
    base = "planar-arm.toml"      # a run config file, relative to the spec (optional)
    budget = 30                   # every run's run.budget (default: the base's)
    torch_threads = 1             # every run's run.torch_threads (default: the base's, else 1)
    evaluate = true               # evaluate each run at its last point (for `aiml summarize SWEEPDIR`)

    [base.method]                 # optional: config sections laid over the base file
    epochs = 20

    [axes]                        # one list per axis; a key is any config field (section.key)
    seed = [0, 1]                 # shorthand of run.seed
    explorer = ["expansion", "random-box"]        # shorthand of explorer.name
    "method.use_integral" = [true, false]

    [variants.random-box-no-integral]   # optional: named overlays, the rows of a table; an axis "variant"
    explorer.name = "random-box"        # over their names, after the [axes] (it varies fastest)
    method.use_integral = false

A run's name is derived from its axis values alone, in the order the spec lists the axes
(``seed=0,explorer=expansion,method.use_integral=true``), so a rerun of the same spec finds the
same files. Nothing here imports a plugin: the configs are resolved in
:mod:`aiml.running.sweep.plan`.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pydantic import Field, ValidationError

from aiml.errors import UsageError
from aiml.running.config import SECTIONS, StrictModel, deep_merge, format_validation_error, load_toml, set_path

#: Axis keys that stand for a config field.
SHORTHANDS = {
    "seed": "run.seed",
    "budget": "run.budget",
    "plant": "plant.name",
    "forward": "forward.name",
    "inverse": "inverse.name",
    "explorer": "explorer.name",
}
#: Fields the sweep sets itself: an axis over them is an error.
NOT_AXES = {
    "run.out": "the sweep names the run files itself (runs/<name>.h5)",
    "run.torch_threads": "it is one value for the whole sweep ([sweep] torch_threads), so workers can be sized by it",
}
#: The axis over the spec's ``[variants]`` (named config overlays).
VARIANT_AXIS = "variant"
#: Longest run name (characters) before it is shortened and given a hash.
MAX_NAME = 160
_UNSAFE = re.compile(r"[^A-Za-z0-9._+-]")


class SweepSection(StrictModel):
    """The ``[sweep]`` table."""

    name: str | None = Field(None, pattern=r"^[A-Za-z0-9][A-Za-z0-9._+-]*$", description="the sweep's name")
    base: str | None = Field(None, description="run config file (TOML), relative to the spec")
    budget: int | None = Field(None, ge=1, le=1_000_000, description="every run's run.budget (count)")
    torch_threads: int | None = Field(None, ge=1, le=256, description="every run's run.torch_threads")
    evaluate: bool = Field(True, description="evaluate each run on its target set at its last point")


@dataclass(frozen=True)
class PlannedRun:
    """One point of the sweep: its name, its axis values (keys as the spec writes them) and its raw config."""

    name: str
    axes: dict[str, Any]
    raw: dict[str, Any]


@dataclass(frozen=True)
class SweepSpec:
    """A parsed spec: the merged base config, the axes (spec order) and the sweep's settings."""

    path: Path
    text: str
    name: str
    base: dict[str, Any]
    axes: dict[str, list[Any]]
    budget: int | None
    torch_threads: int
    evaluate: bool
    variants: dict[str, dict[str, Any]] | None = None  # name -> config overlay; the axis "variant" when given

    def field(self, axis: str) -> str:
        """The config field (``section.key``) an axis key stands for (``variants`` for the variant axis)."""
        if axis == VARIANT_AXIS and self.variants:
            return "variants"
        return SHORTHANDS.get(axis, axis)

    def expand(self) -> list[PlannedRun]:
        """The cartesian product of the axes, the first axis varying slowest; names unique and stable."""
        keys = list(self.axes)
        combos = [dict(zip(keys, values, strict=True)) for values in itertools.product(*self.axes.values())]
        names = [run_name(combo) for combo in combos]
        clashes = {n for n in names if names.count(n) > 1}
        names = [f"{n}-{_digest(c)}" if n in clashes else n for n, c in zip(names, combos, strict=True)]
        return [PlannedRun(name, combo, self.raw_config(combo)) for name, combo in zip(names, combos, strict=True)]

    def raw_config(self, combo: dict[str, Any]) -> dict[str, Any]:
        """The base with one run's axis values, budget and thread count laid over it."""
        raw = deep_merge(self.base, {})
        run = raw.setdefault("run", {})
        if self.budget is not None:
            run["budget"] = self.budget
        run["torch_threads"] = self.torch_threads
        for key, value in combo.items():
            if key == VARIANT_AXIS and self.variants:
                raw = deep_merge(raw, self.variants[value])
                continue
            set_path(raw, self.field(key).split("."), value)
        return raw


def render_value(value: Any) -> str:
    """An axis value as run names and ``--only`` write it (strings bare, the rest as compact JSON)."""
    if isinstance(value, str):
        return value
    return json.dumps(value, separators=(",", ":"), sort_keys=True)


def _digest(combo: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(combo, sort_keys=True).encode()).hexdigest()[:8]


def run_name(combo: dict[str, Any]) -> str:
    """``key=value,key=value`` of one run's axis values, safe as a file name; long names end in a hash."""
    name = ",".join(f"{_UNSAFE.sub('_', key)}={_UNSAFE.sub('_', render_value(value))}" for key, value in combo.items())
    if not combo:
        return "run"
    if len(name) > MAX_NAME:
        name = f"{name[:MAX_NAME]}-{_digest(combo)}"
    return name


def _flatten(table: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{"method": {"c": [..]}}`` (TOML's bare dotted keys) -> ``{"method.c": [..]}``; quoted keys stay."""
    out: dict[str, Any] = {}
    for key, value in table.items():
        dotted = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(_flatten(value, f"{dotted}."))
        else:
            out[dotted] = value
    return out


def _check_axis(key: str, values: Any, where: str) -> None:
    field = SHORTHANDS.get(key, key)
    parts = field.split(".")
    if len(parts) < 2 or not all(parts):
        shorthands = ", ".join(SHORTHANDS)
        raise UsageError(
            f"{where}: axis {key!r} is not a config field; use section.key (e.g. method.c) or {shorthands}"
        )
    if parts[0] not in SECTIONS:
        raise UsageError(f"{where}: axis {key!r}: unknown section {parts[0]!r}; allowed: {', '.join(SECTIONS)}")
    if field in NOT_AXES:
        raise UsageError(f"{where}: {field} cannot be an axis: {NOT_AXES[field]}")
    if not isinstance(values, list):
        raise UsageError(f"{where}: axis {key!r} must be a list of values (e.g. {key} = [0, 1]), got {values!r}")
    if not values:
        raise UsageError(f"{where}: axis {key!r} is empty; give at least one value")
    rendered = [json.dumps(v, sort_keys=True) for v in values]
    twice = sorted({r for r in rendered if rendered.count(r) > 1})
    if twice:
        raise UsageError(f"{where}: axis {key!r} lists {', '.join(twice)} more than once")


def _check_variants(table: Any, where: str) -> dict[str, dict[str, Any]]:
    """The ``[variants.NAME]`` tables: each a config overlay of known sections, without the sweep's own fields."""
    if table is None:
        return {}
    if not isinstance(table, dict) or not all(isinstance(v, dict) for v in table.values()):
        raise UsageError(f"{where}: [variants] must hold tables [variants.NAME] of config sections")
    for name, overlay in table.items():
        if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9._+-]*", name):
            raise UsageError(f"{where}: variant name {name!r}: use letters, digits and ._+- only")
        unknown = sorted(set(overlay) - set(SECTIONS))
        if unknown:
            raise UsageError(
                f"{where}: [variants.{name}] has unknown section(s) {unknown}; allowed: {', '.join(SECTIONS)}"
            )
        for field, why in NOT_AXES.items():
            section, key = field.split(".")
            if key in overlay.get(section, {}):
                raise UsageError(f"{where}: [variants.{name}] sets {field}, which a variant cannot: {why}")
    return dict(table)


def load_spec(path: Path) -> SweepSpec:
    """Read and check a spec file; every problem is one :class:`UsageError` naming the spec and the field."""
    where = f"sweep spec {str(path)!r}"
    if not path.is_file():
        raise UsageError(f"{where} does not exist")
    try:
        text = path.read_text(encoding="utf-8")
        data = tomllib.loads(text)
    except UnicodeDecodeError as exc:
        raise UsageError(f"{where} is not a TOML text file (not UTF-8 at byte {exc.start})") from exc
    except tomllib.TOMLDecodeError as exc:
        raise UsageError(f"{where} is not valid TOML: {exc}") from exc
    unknown = sorted(set(data) - {"sweep", "base", "axes", "variants"})
    if unknown:
        raise UsageError(f"{where}: unknown table(s) {unknown}; allowed: sweep, base, axes, variants")
    try:
        section = SweepSection.model_validate(data.get("sweep", {}))
    except ValidationError as exc:
        raise UsageError(f"{where}: {format_validation_error(exc, 'sweep')}") from exc
    base: dict[str, Any] = {}
    if section.base is not None:
        base = load_toml(path.parent / section.base)
    inline = data.get("base", {})
    unknown = sorted(set(inline) - set(SECTIONS))
    if unknown:
        raise UsageError(f"{where}: [base] has unknown section(s) {unknown}; allowed: {', '.join(SECTIONS)}")
    base = deep_merge(base, inline)
    if base.get("run", {}).get("out") is not None:
        raise UsageError(f"{where}: the base sets run.out, but a sweep names its run files itself; remove it")
    variants = _check_variants(data.get("variants"), where)
    axes_table = data.get("axes", {})
    if not isinstance(axes_table, dict) or (not axes_table and not variants):
        raise UsageError(f"{where}: no [axes] table; give at least one axis, e.g. seed = [0, 1]")
    axes = _flatten(axes_table)
    if VARIANT_AXIS in axes:
        raise UsageError(f"{where}: {VARIANT_AXIS!r} is not an axis key; name the variants in [variants.NAME] tables")
    fields = [SHORTHANDS.get(k, k) for k in axes]
    for key, values in axes.items():
        _check_axis(key, values, where)
    twice = sorted({f for f in fields if fields.count(f) > 1})
    if twice:
        raise UsageError(f"{where}: {', '.join(twice)} is given by two axes (a shorthand and its field?)")
    threads = section.torch_threads or base.get("run", {}).get("torch_threads") or 1
    if not isinstance(threads, int) or isinstance(threads, bool) or threads < 1:
        raise UsageError(f"{where}: run.torch_threads of the base must be a positive whole number, got {threads!r}")
    if variants:
        axes = {**axes, VARIANT_AXIS: list(variants)}  # fastest: a partial sweep has every variant
    return SweepSpec(
        path=path,
        text=text,
        name=section.name or _UNSAFE.sub("_", path.stem),
        base=base,
        axes=axes,
        variants=variants or None,
        budget=section.budget,
        torch_threads=int(threads),
        evaluate=section.evaluate,
    )
