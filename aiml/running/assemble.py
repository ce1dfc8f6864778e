"""From a raw config mapping to validated plugin configs and built plugin instances.

Resolution (see :mod:`aiml.running.config` for the precedence): the plant is looked up first,
because its ``method_defaults`` fill the method and learner sections before the user's
values are laid over them; then every section is validated by its model, the plugins'
by their own nested ``Config``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pydantic import BaseModel, ValidationError

from aiml.errors import PluginError, UsageError
from aiml.protocols import PluginContext, Problem
from aiml.running import registry
from aiml.running.config import (
    DEFAULT_PLUGINS,
    PLUGIN_SECTIONS,
    MethodConfig,
    RunConfig,
    RunSection,
    deep_merge,
    format_validation_error,
    with_older_runs_values,
)
from aiml.types import Box

SEED_STREAMS = ("plant", "forward", "inverse", "explorer", "noise", "evaluation")


@dataclass
class Resolved:
    """A validated run config with its plugin classes and plugin config objects."""

    config: RunConfig
    classes: dict[str, type[Any]]
    plugin_configs: dict[str, BaseModel]
    warnings: list[str] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        return self.config.model_dump(mode="json")


def _validate(model: type[BaseModel], data: dict[str, Any], section: str) -> BaseModel:
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise UsageError(format_validation_error(exc, section)) from exc


def _plant_defaults(
    plant_name: str, defaults: dict[str, Any], classes: dict[str, type[Any]], warnings: list[str]
) -> dict[str, Any]:
    """The sections of a plant's ``method_defaults`` that apply to this run's plugins.

    A key the core ``method`` section does not know is an error (a typo such as ``betta`` would
    otherwise be dropped silently). A key the chosen learner plugin does not know is a warning:
    a plant may suggest settings of the built-in ``krr`` while the user picked another model.
    """
    kept: dict[str, Any] = {}
    for section, values in defaults.items():
        if section == "method":
            unknown = sorted(set(values) - set(MethodConfig.model_fields))
            if unknown:
                raise PluginError(
                    f"plant {plant_name!r}: method_defaults sets unknown method field(s) {unknown}; "
                    f"allowed: {', '.join(MethodConfig.model_fields)}"
                )
            kept["method"] = dict(values)
        elif section in ("forward", "inverse", "explorer"):
            fields = classes[section].Config.model_fields
            unknown = sorted(set(values) - set(fields) - {"name"})
            if unknown:
                warnings.append(
                    f"plant {plant_name!r} suggests {section} option(s) {unknown} that the {section} "
                    f"plugin does not have; ignored"
                )
            kept[section] = {k: v for k, v in values.items() if k in fields}
        else:
            raise PluginError(f"plant {plant_name!r} returned defaults for unknown section {section!r}")
    return kept


def resolve(raw: dict[str, Any], apply_plant_defaults: bool = True) -> Resolved:
    """Validate ``raw`` (file + ``--set`` + CLI merged) into a :class:`Resolved` config.

    With ``apply_plant_defaults=False`` (a stored config: resuming a run, or comparing one with a
    sweep's plan) the plant's defaults are not consulted, and a field the stored config lacks
    takes the value it declares for older runs (:func:`aiml.running.config.older_runs`), else its default.
    """
    names = {role: str(raw.get(role, {}).get("name", DEFAULT_PLUGINS[role])) for role in PLUGIN_SECTIONS}
    classes = {role: registry.load(role, names[role]) for role in PLUGIN_SECTIONS}
    if not apply_plant_defaults:
        models: dict[str, type[BaseModel]] = {"run": RunSection, "method": MethodConfig}
        models.update({role: classes[role].Config for role in PLUGIN_SECTIONS})
        raw = {**raw, **{s: with_older_runs_values(m, raw.get(s, {})) for s, m in models.items()}}
    plant_options = {k: v for k, v in raw.get("plant", {}).items() if k != "name"}
    plant_config = _validate(classes["plant"].Config, plant_options, "plant")
    merged = dict(raw)
    warnings: list[str] = []
    if apply_plant_defaults:
        defaults = classes["plant"].method_defaults(plant_config) or {}
        merged = deep_merge(_plant_defaults(names["plant"], defaults, classes, warnings), raw)
    run = _validate(RunSection, merged.get("run", {}), "run")
    method = _validate(MethodConfig, merged.get("method", {}), "method")
    plugin_configs: dict[str, BaseModel] = {"plant": plant_config}
    for role in ("forward", "inverse", "explorer"):
        options = {k: v for k, v in merged.get(role, {}).items() if k != "name"}
        plugin_configs[role] = _validate(classes[role].Config, options, role)
    config = RunConfig(
        run=run,
        method=method,
        **{role: {"name": names[role], **plugin_configs[role].model_dump(mode="json")} for role in PLUGIN_SECTIONS},
    )
    return Resolved(config, classes, plugin_configs, warnings)


def _check_method_against_problem(method: MethodConfig, problem: Problem, plant_name: str) -> None:
    """Shapes the method section can only be checked against once the plant is known (before any file)."""
    for name in ("beta", "beta_explore"):
        value = getattr(method, name)
        if isinstance(value, list) and len(value) not in (1, problem.d):
            raise UsageError(
                f"method.{name}: {len(value)} values, but plant {plant_name!r} has {problem.d} outputs; "
                f"give one value, one per output, or 'auto'"
            )
        values = value if isinstance(value, list) else [value]
        if any(isinstance(v, float | int) and v <= 0 for v in values):
            raise UsageError(f"method.{name}: must be positive (got {value!r})")


def seed_streams(seed: int) -> dict[str, tuple[np.random.Generator, int]]:
    """One independent generator and torch seed per consumer, all derived from the run seed."""
    children = np.random.SeedSequence(seed).spawn(len(SEED_STREAMS))
    return {
        name: (np.random.Generator(np.random.PCG64(child)), int(child.generate_state(1, np.uint32)[0]))
        for name, child in zip(SEED_STREAMS, children, strict=True)
    }


@dataclass
class Plugins:
    plant: Any
    forward: Any
    inverse: Any
    explorer: Any
    problem: Problem
    streams: dict[str, tuple[np.random.Generator, int]]


def build(resolved: Resolved, plant: Any = None) -> Plugins:
    """Instantiate the four plugins of a resolved config (``plant`` may be passed in, e.g. a replay)."""
    cfg = resolved.config
    streams = seed_streams(cfg.run.seed)
    device = cfg.run.device
    if device.startswith("cuda"):
        import torch

        if not torch.cuda.is_available():
            raise UsageError(f"run.device: {device!r} requested but no CUDA device is available; use 'cpu'")

    def context(role: str, problem: Problem | None) -> PluginContext:
        rng, tseed = streams[role]
        return PluginContext(rng=rng, torch_seed=tseed, device=device, problem=problem)

    if plant is None:
        try:
            plant = resolved.classes["plant"](resolved.plugin_configs["plant"], context("plant", None))
        except (ValueError, TypeError) as exc:
            raise UsageError(f"plant {cfg.plugin_name('plant')!r}: {exc}") from exc
    box = cfg.method.bounding_box
    bounding_box = Box(tuple(box.low), tuple(box.high)) if box is not None else plant.bounding_box
    if bounding_box.dim != plant.bounding_box.dim:
        raise UsageError(
            f"method.bounding_box has {bounding_box.dim} dimensions, the plant's outcome {plant.bounding_box.dim}"
        )
    problem = Problem(
        limits=plant.limits,
        bounding_box=bounding_box,
        x_units=plant.x_units,
        u0=tuple(float(v) for v in plant.u0),
    )
    _check_method_against_problem(cfg.method, problem, cfg.plugin_name("plant"))
    built = {
        role: resolved.classes[role](resolved.plugin_configs[role], context(role, problem))
        for role in ("forward", "inverse", "explorer")
    }
    return Plugins(plant=plant, problem=problem, streams=streams, **built)
