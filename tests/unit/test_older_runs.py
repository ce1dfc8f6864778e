"""A stored config that lacks a field added since resolves as the run was made (`older_runs`), and the sweep says so."""

from __future__ import annotations

from pydantic import BaseModel, Field

from aiml.running.assemble import resolve
from aiml.running.config import older_runs, with_older_runs_values
from aiml.running.sweep.task import config_differences, stored_as_resolved


class Settings(BaseModel):
    changed_default: bool = Field(
        True, description="added with a default that changes results", json_schema_extra=older_runs(False)
    )
    off_by_default: bool = Field(False, description="added off by default: older runs had it off")


def test_an_absent_field_takes_its_older_runs_value_and_a_present_one_is_kept():
    assert with_older_runs_values(Settings, {}) == {"changed_default": False}
    assert with_older_runs_values(Settings, {"changed_default": True}) == {"changed_default": True}
    assert Settings(**with_older_runs_values(Settings, {})).off_by_default is False


def _sim_arm_config_from_before(*fields: tuple[str, str]) -> dict:
    """Today's resolved sim-arm config with ``fields`` removed, as a run file written before they existed stores it."""
    config = resolve({"plant": {"name": "sim-arm"}}).as_dict()
    for section, key in fields:
        del config[section][key]
    return config


def test_a_sim_arm_run_from_before_the_fixed_point_test_resumes_without_it():
    old = _sim_arm_config_from_before(("plant", "fixed_point_at_timeout"), ("method", "adaptive_noise"))
    resumed = resolve(old, apply_plant_defaults=False).as_dict()
    assert resumed["plant"]["fixed_point_at_timeout"] is False  # as the run was made
    assert resumed["method"]["adaptive_noise"] is False  # the old default (on by default since 2026-12-21)
    new = resolve({"plant": {"name": "sim-arm"}}).as_dict()
    assert new["plant"]["fixed_point_at_timeout"] is True and new["method"]["adaptive_noise"] is True  # new runs


def test_a_sweep_plan_compares_a_stored_config_as_resumed():
    plan = resolve({"plant": {"name": "sim-arm", "fixed_point_at_timeout": False}}).as_dict()
    plan["method"]["adaptive_noise"] = False  # a spec that pins the old default matches a run from before the field
    off_only = _sim_arm_config_from_before(("method", "adaptive_noise"))
    off_only["plant"]["fixed_point_at_timeout"] = False
    assert config_differences(stored_as_resolved(off_only), plan) == []
    assert config_differences(off_only, plan) == ["method.adaptive_noise: None -> False"]  # what a raw compare said
    plan = resolve({"plant": {"name": "sim-arm"}}).as_dict()  # today's defaults: that run is another config
    assert config_differences(stored_as_resolved(off_only), plan) == [
        "method.adaptive_noise: False -> True",
        "plant.fixed_point_at_timeout: False -> True",
    ]
    changed = _sim_arm_config_from_before(("plant", "fixed_point_at_timeout"))
    assert config_differences(stored_as_resolved(changed), plan) == ["plant.fixed_point_at_timeout: False -> True"]


def test_a_stored_config_that_no_longer_resolves_is_compared_as_stored():
    stored = {"plant": {"name": "no-such-plant"}, "method": {}}
    assert stored_as_resolved(stored) is stored
