"""The CLI as a user drives it: the quick path, JSON output, and every bad-input case."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest

from tests.conftest import FAST_SETS, run_cli, run_cli_in_process
from tests.conftest import assert_clean_failure as _assert_clean_failure

#: one xdist worker runs this module, so its module-scoped fixture is built once (`make test` runs -n 2)
pytestmark = pytest.mark.xdist_group("cli-short-run")


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    """`aiml explore` with no --out, from a fresh working directory: a file under runs/."""
    cwd = tmp_path_factory.mktemp("user")
    proc = run_cli("explore", "--plant", "planar-arm", "--budget", "12", "--seed", "1", "-q", *FAST_SETS, cwd=cwd)
    assert proc.returncode == 0, proc.stderr
    return cwd, proc


def test_explore_without_out_writes_under_runs_and_prints_the_path(short_run):
    cwd, proc = short_run
    printed = proc.stdout.strip().splitlines()[-1]
    assert printed.startswith("runs/planar-arm-") and printed.endswith(".h5")
    with h5py.File(cwd / printed) as f:
        assert f["samples"].attrs["committed"] == 12
        assert f.attrs["status"] == "complete"
        config = json.loads(f.attrs["config"])
        assert config["run"]["budget"] == 12 and config["forward"]["length_scale"] == "auto"
        assert config["method"]["c"] == 0.02  # the plant's default, recorded resolved
        meta = json.loads(f.attrs["meta"])
        assert meta["versions"]["plugins"]["plant"]["distribution"] == "aiml-std"
        assert "torch" in meta["versions"]["libraries"]


def test_evaluate_without_run_file_uses_the_newest_and_prints_json(short_run):
    cwd, _ = short_run
    proc = run_cli("evaluate", "--targets", "grid137", "--json", cwd=cwd)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)
    for key in (
        "n_targets",
        "mean_error",
        "std_error",
        "median_error",
        "max_error",
        "mean_estimate",
        "bound_holds_fraction",
    ):
        assert key in summary
    assert summary["n_targets"] == 137 and summary["n_points"] == 12
    assert 0 <= summary["bound_holds_fraction"] <= 1 and summary["mean_error"] > 0
    with h5py.File(cwd / summary["run_file"]) as f:
        group = f["evaluations"]["grid137@12"]
        assert group["error"].shape == (137,) and group["reached"].shape == (137, 2)
        assert np.allclose(np.mean(group["error"][:]), summary["mean_error"])
        inside = group["estimate"][:] < summary["certainty"]  # the split at the run's c
        assert summary["inside_xc_targets"] == int(inside.sum())
        if inside.any():
            assert np.isclose(summary["inside_xc_mean_error"], np.mean(group["error"][:][inside]))


def test_evaluate_with_a_targets_file(short_run, tmp_path):
    cwd, _ = short_run
    targets = tmp_path / "t.csv"
    np.savetxt(targets, [[0.5, 0.35], [0.4, 0.4]], delimiter=",")
    proc = run_cli("evaluate", "--targets", str(targets), "--json", cwd=cwd)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["n_targets"] == 2


def test_plugins_list_json_and_show():
    proc = run_cli("plugins", "list", "--json")
    assert proc.returncode == 0
    listing = json.loads(proc.stdout)
    assert "planar-arm" in {p["name"] for p in listing["plant"]}
    proc = run_cli("plugins", "show", "krr", "--json")
    assert proc.returncode == 0, proc.stderr
    assert "length_scale" in json.loads(proc.stdout)["config"]


def test_config_validate_prints_the_resolved_config(tmp_path):
    f = tmp_path / "ok.toml"
    f.write_text('[plant]\nname = "planar-arm"\n[method]\nc = 0.01\n')
    proc = run_cli("config", "validate", str(f), "--json")
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["method"]["c"] == 0.01


@pytest.mark.parametrize(
    ("args", "needles"),
    [
        (["--plant", "nope"], ["unknown plant plugin 'nope'", "planar-arm"]),
        (["--explorer", "nope"], ["unknown explorer plugin", "fill-distance"]),
        (["--budget", "0"], ["run.budget", "greater than or equal to 1"]),
        (["--set", "method.c=-1"], ["method.c", "greater than 0"]),
        (["--set", "forward.length_scale=[1, 2]"], ["length_scale"]),
        (["--device", "tpu"], ["run.device"]),
        (["--set", "method.beta=[1,2,3]"], ["method.beta", "3 values", "2 outputs"]),
        (["--set", "method.beta=nan"], ["method.beta", "finite number"]),
        (["--set", "method.beta=-1"], ["method.beta", "positive"]),
        (["--set", "method.trust_radius=inf"], ["method.trust_radius", "finite number"]),
        (["--set", "method.c=nan"], ["method.c"]),
        (["--set", "forward.length_scale=nan"], ["forward.length_scale", "finite number"]),
        (["--set", "method.bounding_box={low=[1,1],high=[0,0]}"], ["method.bounding_box", "low < high"]),
        (["--set", "method.bounding_box={low=[0],high=[1]}"], ["method.bounding_box", "dimensions"]),
        (["--set", "method.bound_floor=0.9"], ["method.bound_floor", "less than or equal to 0.5"]),
        # refused by the learner's capability check, after the plugins are built: still no file
        (["--explorer", "fill-distance", "--set", "method.training_set=explorer"], ["method.training_set"]),
    ],
)
def test_bad_explore_input_is_one_line_exit_2_and_no_file(tmp_path, args, needles):
    out = tmp_path / "run.h5"
    proc = run_cli_in_process("explore", "--out", str(out), "-q", *args, cwd=tmp_path)
    _assert_clean_failure(proc, *needles)
    assert not out.exists() and not (tmp_path / "runs").exists()


def test_a_config_file_of_random_bytes(tmp_path):
    bad = tmp_path / "bytes.toml"
    bad.write_bytes(bytes(np.random.default_rng(0).integers(128, 256, 300, dtype=np.uint8)))
    out = tmp_path / "run.h5"
    _assert_clean_failure(
        run_cli("explore", "--config", str(bad), "--out", str(out), cwd=tmp_path), "not a TOML text file"
    )
    assert not out.exists()


@pytest.mark.parametrize("where", ["a file as folder", "a folder that takes no files"])
def test_an_out_path_that_cannot_be_created(tmp_path, where):
    if where == "a file as folder":
        (tmp_path / "afile").write_text("")
        out, needle = tmp_path / "afile" / "x.h5", "is a file, not a folder"
    else:
        out, needle = "/proc/aiml-test.h5", "cannot create"
    _assert_clean_failure(run_cli_in_process("explore", "--out", str(out), "-q", "--budget", "3", cwd=tmp_path), needle)
    assert list(tmp_path.glob(".*creating*")) == []


def test_malformed_toml(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[method\nc = 0.1\n")
    out = tmp_path / "run.h5"
    _assert_clean_failure(
        run_cli_in_process("explore", "--config", str(bad), "--out", str(out), cwd=tmp_path), "not valid TOML"
    )
    assert not out.exists()
    _assert_clean_failure(run_cli_in_process("config", "validate", str(bad)), "not valid TOML")


def test_missing_run_file(tmp_path):
    _assert_clean_failure(run_cli("evaluate", str(tmp_path / "none.h5")), "does not exist")  # a real process
    _assert_clean_failure(run_cli_in_process("resume", str(tmp_path / "none.h5")), "does not exist")
    _assert_clean_failure(run_cli_in_process("evaluate", cwd=tmp_path), "no run file given")


def test_newer_or_foreign_run_file(short_run, tmp_path):
    cwd, proc = short_run
    src = cwd / proc.stdout.strip().splitlines()[-1]
    newer = tmp_path / "newer.h5"
    newer.write_bytes(src.read_bytes())
    with h5py.File(newer, "r+") as f:
        f.attrs["schema_version"] = 99
    _assert_clean_failure(run_cli_in_process("evaluate", str(newer)), "schema version 99", "upgrade aiml")
    foreign = tmp_path / "foreign.h5"
    with h5py.File(foreign, "w") as f:
        f["x"] = 1
    _assert_clean_failure(run_cli_in_process("evaluate", str(foreign)), "not an aiml run file")
    garbage = tmp_path / "garbage.h5"
    garbage.write_text("not hdf5")
    _assert_clean_failure(run_cli_in_process("evaluate", str(garbage)), "not a readable HDF5 file")


def test_run_file_with_garbage_attributes(short_run, tmp_path):
    cwd, proc = short_run
    src = cwd / proc.stdout.strip().splitlines()[-1]
    for attribute, value, needle in [
        ("schema_version", "x.y", "not a version number"),
        ("config", "{not json", "stored config is not readable JSON"),
        ("config", "[1, 2]", "not a run config"),
    ]:
        broken = tmp_path / f"broken-{attribute}.h5"
        broken.write_bytes(src.read_bytes())
        with h5py.File(broken, "r+") as f:
            f.attrs[attribute] = value
        _assert_clean_failure(run_cli_in_process("evaluate", str(broken)), needle)
        _assert_clean_failure(run_cli_in_process("resume", str(broken)), needle)


def test_a_truncated_run_file_is_called_truncated_not_locked(short_run, tmp_path):
    cwd, proc = short_run
    src = cwd / proc.stdout.strip().splitlines()[-1]
    cut = tmp_path / "cut.h5"
    cut.write_bytes(src.read_bytes()[: src.stat().st_size // 2])
    failure = run_cli_in_process("evaluate", str(cut))
    _assert_clean_failure(failure, "truncated or damaged")
    assert "another process" not in failure.stderr


@pytest.mark.parametrize(
    ("content", "needle"),
    [
        (np.array([["a", "b"], ["c", "d"]]), "dtype <U1"),
        (np.array([[1 + 2j, 0], [0, 1]]), "dtype complex128"),
        (np.array([[True, False]]), "dtype bool"),
        ("", "holds no targets"),
    ],
)
def test_targets_files_that_hold_no_positions(short_run, tmp_path, content, needle):
    cwd, _ = short_run
    if isinstance(content, str):
        path = tmp_path / "empty.csv"
        path.write_text(content)
    else:
        path = tmp_path / "targets.npy"
        np.save(path, content)
    _assert_clean_failure(run_cli_in_process("evaluate", "--targets", str(path), cwd=cwd), needle)


def test_resume_to_a_budget_below_the_rows_is_refused_and_changes_nothing(short_run):
    cwd, proc = short_run
    path = cwd / proc.stdout.strip().splitlines()[-1]
    _assert_clean_failure(run_cli_in_process("resume", str(path), "--budget", "5", cwd=cwd), "below the 12 points")
    with h5py.File(path, "r") as f:
        assert json.loads(f.attrs["config"])["run"]["budget"] == 12


@pytest.mark.parametrize(
    ("command", "assignment", "needle"),
    [
        ("resume", "plant.link_lengths=[0.3,0.3]", "planar-arm declares none"),
        ("resume", "method.beta=3", "only the plant's connection options"),
        ("evaluate", "run.seed=4", "only the plant's connection options"),
        ("evaluate", "plant", "section.key=value"),
    ],
)
def test_a_stored_run_takes_only_connection_options(short_run, command, assignment, needle):
    cwd, proc = short_run
    path = cwd / proc.stdout.strip().splitlines()[-1]
    with h5py.File(path, "r") as f:
        before = f.attrs["config"]
    _assert_clean_failure(run_cli_in_process(command, str(path), "--set", assignment, cwd=cwd), needle)
    with h5py.File(path, "r") as f:
        assert f.attrs["config"] == before


def test_report_on_refused_input_leaves_no_folder(short_run, tmp_path):
    cwd, proc = short_run
    path = cwd / proc.stdout.strip().splitlines()[-1]
    folder = tmp_path / "report"
    _assert_clean_failure(
        run_cli_in_process("report", str(path), "--targets", "grid999", "--out", str(folder), cwd=cwd), "grid999"
    )
    assert not folder.exists()


def test_targets_file_of_the_wrong_shape(short_run, tmp_path):
    cwd, _ = short_run
    bad = tmp_path / "t.csv"
    np.savetxt(bad, np.zeros((4, 3)), delimiter=",")
    _assert_clean_failure(
        run_cli_in_process("evaluate", "--targets", str(bad), cwd=cwd), "expected an array of shape (K, 2)"
    )
    _assert_clean_failure(run_cli_in_process("evaluate", "--targets", "grid999", cwd=cwd), "grid137")


def test_existing_out_is_refused(short_run):
    cwd, proc = short_run
    existing = proc.stdout.strip().splitlines()[-1]
    _assert_clean_failure(run_cli_in_process("explore", "--out", existing, "-q", cwd=cwd), "already exists")


def test_plants_probe_reports_timing_and_norms():
    proc = run_cli("plants", "probe", "planar-arm", "--norms", "--samples", "200", "--length-scale", "0.5", "--json")
    assert proc.returncode == 0, proc.stderr
    data = json.loads(proc.stdout)
    assert data["u0"] == [0.5, 0.5, 0.5] and len(data["x_u0"]) == 2
    assert data["all_inside_bounding_box"] and data["seconds_per_equilibrium"] > 0
    norms = data["rkhs_norms"]["0.5"]
    assert all(0.5 < v < 2.0 for v in norms["norm_by_n"]["200"])
    assert norms["suggested_beta"] > max(norms["norm_by_n"]["200"])


def test_evaluate_defaults_to_the_runs_own_targets(tmp_path):
    """A run that stored run.eval_targets (here a file) is evaluated on them when --targets is not given."""
    targets = tmp_path / "mine.csv"
    np.savetxt(targets, [[0.3, 0.3], [0.4, 0.2], [0.2, 0.5]], delimiter=",")
    out = tmp_path / "run.h5"
    proc = run_cli_in_process(
        "explore",
        "--plant",
        "planar-arm",
        "--budget",
        "8",
        "-q",
        "--out",
        str(out),
        "--set",
        f"run.eval_targets='{targets}'",
        *FAST_SETS,
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr
    evaluated = run_cli("evaluate", str(out), "--json", cwd=tmp_path)
    assert evaluated.returncode == 0, evaluated.stderr
    summary = json.loads(evaluated.stdout)
    assert summary["targets"] == "mine" and summary["n_targets"] == 3
    summarized = run_cli_in_process("summarize", str(out), "--json", cwd=tmp_path)
    assert summarized.returncode == 0, summarized.stderr
    assert json.loads(summarized.stdout)["targets"] == "mine"


def test_config_validate_without_a_file_and_from_stdin(tmp_path):
    import subprocess
    import sys

    proc = run_cli_in_process("config", "validate", "--plant", "sim-arm", "--json")
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["plant"]["name"] == "sim-arm"
    piped = subprocess.run(
        [sys.executable, "-m", "aiml.cli.main", "config", "validate", "-", "--json"],
        input="[method]\nc = 0.03\n",
        capture_output=True,
        text=True,
    )
    assert piped.returncode == 0, piped.stderr
    assert json.loads(piped.stdout)["method"]["c"] == 0.03


def test_plugins_show_lists_a_plants_method_defaults():
    proc = run_cli_in_process("plugins", "show", "sim-arm", "--json")
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["method_defaults"]["method"]["c"] == 0.02
