"""`aiml sweep`: local and Dask executors give the same files, reruns skip or resume, kill -9 is survived,
and `aiml summarize SWEEPDIR` groups per axis value."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from aiml.store.runfile import RunFile
from tests.conftest import FAST, run_cli_in_process
from tests.conftest import assert_clean_failure as _assert_clean_failure

#: one xdist worker runs this module, so its module-scoped fixture is built once (`make test` runs -n 2)
pytestmark = pytest.mark.xdist_group("sweep")

BUDGET = 12
NAMES = [
    "seed=0,method.use_integral=true",
    "seed=0,method.use_integral=false",
    "seed=1,method.use_integral=true",
    "seed=1,method.use_integral=false",
]
COLUMNS = ("u", "x", "target", "settled", "in_data", "phase")


def write_spec(folder: Path, extra: str = "") -> Path:
    """A 2 x 2 planar-arm sweep of 12 points a run, with the test suite's fast method settings."""
    method = "\n".join(f"{key} = {value}" for key, value in FAST["method"].items())
    spec = folder / "tiny-sweep.toml"
    spec.write_text(
        textwrap.dedent(
            f"""
            [sweep]
            name = "tiny"
            budget = {BUDGET}
            [base.plant]
            name = "planar-arm"
            [base.run]
            eval_every = 6
            [base.method]
            """
        )
        + method
        + "\n"
        + extra
        + textwrap.dedent(
            """
            [axes]
            seed = [0, 1]
            "method.use_integral" = [true, false]
            """
        )
    )
    return spec


def _content(path: Path) -> dict[str, np.ndarray]:
    """Everything of a run file that must not depend on the executor: rows, metrics, evaluations."""
    with RunFile.open(path) as run:
        out = {f"samples/{k}": v for k, v in run.samples().items() if k in COLUMNS}
        out |= {f"metrics/{k}": v for k, v in run.metrics().items() if k != "learner_s"}
        for name in run.evaluations():
            arrays = run.read_evaluation(name)
            out |= {f"evaluations/{name}/{k}": v for k, v in arrays.items()}
        out["config"] = np.array(json.dumps(run.config, sort_keys=True))
        out["status"] = np.array(run.status)
    return out


def _assert_same_files(a: Path, b: Path) -> None:
    for name in NAMES:
        left, right = _content(a / "runs" / f"{name}.h5"), _content(b / "runs" / f"{name}.h5")
        assert left.keys() == right.keys(), name
        for key in left:
            assert np.array_equal(left[key], right[key], equal_nan=left[key].dtype.kind == "f"), (name, key)


def _rows_now(path: Path) -> int:
    """Committed rows of a file another process may be writing (0 while unreadable)."""
    try:
        with h5py.File(path, "r", locking=False) as f:
            return int(f["samples"].attrs["committed"])
    except (OSError, KeyError):
        return 0


@pytest.fixture(scope="module")
def local_sweep(tmp_path_factory):
    """The tiny sweep on the local executor (2 pool processes), as a user runs it."""
    folder = tmp_path_factory.mktemp("sweep")
    spec = write_spec(folder)
    proc = run_cli_in_process("sweep", str(spec), "--workers", "2", "--out", str(folder / "local"), cwd=folder)
    assert proc.returncode == 0, proc.stderr
    return folder, spec, proc


def test_local_executor_runs_every_point_with_one_progress_line_each(local_sweep):
    folder, spec, proc = local_sweep
    out = folder / "local"
    assert proc.stdout.strip() == str(out)
    for name in NAMES:
        assert f"{name}: {BUDGET}/{BUDGET} points, finished" in proc.stderr
        with RunFile.open(out / "runs" / f"{name}.h5") as run:
            assert run.n_rows == BUDGET and run.status == "complete"
            assert run.config["run"]["torch_threads"] == 1
            assert run.evaluations() == ["grid137@12", "grid137@6"]
    assert "sweep tiny: 4 runs (4 finished)" in proc.stderr
    # not a terminal: no bars cut to an unknown width, but whole lines for each start and the total
    assert "━" not in proc.stderr and "…" not in proc.stderr
    for name in NAMES:
        assert f"{name}: starting at 0/{BUDGET} points" in proc.stderr
    assert f"total: {4 * BUDGET}/{4 * BUDGET} points, 4/4 runs ended" in proc.stderr
    assert (out / "spec.toml").read_text() == spec.read_text()
    index = json.loads((out / "index.json").read_text())
    assert [r["name"] for r in index["runs"]] == NAMES
    assert index["runs"][1]["axes"] == {"seed": 0, "method.use_integral": False}
    assert index["runs"][1]["file"] == f"runs/{NAMES[1]}.h5"
    assert index["fields"] == {"seed": "run.seed", "method.use_integral": "method.use_integral"}


def test_a_rerun_skips_every_finished_run_without_touching_its_file(local_sweep):
    folder, spec, _ = local_sweep
    out = folder / "local"
    before = {p.name: (p.stat().st_mtime_ns, p.read_bytes()) for p in (out / "runs").glob("*.h5")}
    proc = run_cli_in_process("sweep", str(spec), "--out", str(out), "-q")
    assert proc.returncode == 0, proc.stderr
    assert "4 runs (4 skipped)" in proc.stderr
    assert {p.name: (p.stat().st_mtime_ns, p.read_bytes()) for p in (out / "runs").glob("*.h5")} == before


def test_dask_local_cluster_writes_the_files_of_the_local_executor(local_sweep):
    folder, spec, _ = local_sweep
    proc = run_cli_in_process(
        "sweep", str(spec), "--executor", "dask", "--workers", "2", "--out", str(folder / "dask"), cwd=folder
    )
    assert proc.returncode == 0, proc.stderr
    assert "LocalCluster of 2 worker process(es)" in proc.stderr
    for name in NAMES:  # progress came back from the worker processes
        assert f"{name}: {BUDGET}/{BUDGET} points, finished" in proc.stderr
    _assert_same_files(folder / "local", folder / "dask")


def test_kill_9_of_a_dask_sweep_then_a_rerun_equals_the_uninterrupted_sweep(local_sweep):
    """SIGKILL a real `aiml sweep --executor dask` while its first runs are under way, then run it again."""
    folder, spec, _ = local_sweep
    out = folder / "killed"
    command = [sys.executable, "-m", "aiml.cli.main", "sweep", str(spec), "--executor", "dask", "--workers", "2"]
    proc = subprocess.Popen(
        [*command, "--out", str(out), "-q"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, cwd=folder
    )
    files = [out / "runs" / f"{name}.h5" for name in NAMES]
    deadline = time.time() + 120
    while time.time() < deadline and proc.poll() is None and max(map(_rows_now, files)) < 2:
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    deadline = time.time() + 30  # the worker processes notice that their nanny is gone and exit
    while time.time() < deadline and any(f.exists() and RunFile.is_being_written(f) for f in files):
        time.sleep(0.1)
    cut = {}
    for path in files:
        if path.exists():
            with RunFile.open(path) as run:
                cut[path.stem] = run.n_rows
                assert run.n_rows - max(run.checkpoints(), default=0) <= 1, "more than the point in flight was lost"
    assert any(0 < n < BUDGET for n in cut.values()), cut
    again = run_cli_in_process("sweep", str(spec), "--executor", "dask", "--workers", "2", "--out", str(out))
    assert again.returncode == 0, again.stderr
    for name, n in cut.items():
        if 0 < n < BUDGET:
            assert f"{name}: {BUDGET}/{BUDGET} points, resumed from {n}" in again.stderr
    _assert_same_files(folder / "local", out)


def test_a_partial_run_is_resumed_to_the_uninterrupted_run(local_sweep, tmp_path):
    from aiml.running.sweep.plan import write_layout
    from aiml.running.sweep.runner import prepare
    from aiml.running.sweep.task import execute

    folder, spec, _ = local_sweep
    sweep = prepare(spec, tmp_path / "partial")
    write_layout(sweep.spec, sweep.folder, sweep.tasks)
    task = sweep.tasks[2]
    first = execute(dataclasses.replace(task, budget=5))
    assert (first.state, first.n_rows) == ("finished", 5)
    assert prepare(spec, tmp_path / "partial").states[task.name] == "partial"
    events = []
    second = execute(task, events.append)
    assert (second.state, second.started_at, second.n_rows) == ("resumed", 5, BUDGET)
    assert events[0]["state"] == "resuming" and events[-1] == {
        "run": task.name,
        "n": 12,
        "budget": 12,
        "state": "running",
    }
    assert [e["n"] for e in events if e["state"] == "running"] == list(range(6, BUDGET + 1))
    left, right = _content(folder / "local" / "runs" / f"{task.name}.h5"), _content(Path(task.path))
    for key in left:
        if not key.startswith("evaluations/grid137@5"):
            assert np.array_equal(left[key], right[key], equal_nan=left[key].dtype.kind == "f"), key


def test_a_run_file_of_another_config_is_refused_before_anything_runs(local_sweep):
    folder, _, _ = local_sweep
    (folder / "other").mkdir()
    changed = write_spec(folder / "other", "c = 0.05\n")
    proc = run_cli_in_process("sweep", str(changed), "--out", str(folder / "local"))
    _assert_clean_failure(proc, "was made with another config", "method.c: 0.02 -> 0.05", "another --out")


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ('[axes]\n"method.use_integrl" = [true]\n', "run method.use_integrl=true"),
        ('[axes]\nexplorer = ["nope"]\n', "unknown explorer plugin 'nope'"),
        ('[axes]\n"method.c" = [-1]\n', "method.c"),
        ("[axes]\nseed = []\n", "axis 'seed' is empty"),
        ("[axes\n", "is not valid TOML"),
    ],
)
def test_a_bad_spec_fails_in_one_line_with_exit_2_and_writes_nothing(tmp_path, text, needle):
    spec = tmp_path / "bad.toml"
    spec.write_text(text)
    proc = run_cli_in_process("sweep", str(spec), "--out", str(tmp_path / "out"), cwd=tmp_path)
    _assert_clean_failure(proc, needle)
    assert not (tmp_path / "out").exists()


def test_only_runs_the_selected_runs_whose_files_equal_the_full_sweeps(local_sweep):
    folder, spec, _ = local_sweep
    out = folder / "only"
    proc = run_cli_in_process("sweep", str(spec), "--only", "seed=1", "--out", str(out), "-q", cwd=folder)
    assert proc.returncode == 0, proc.stderr
    assert "sweep tiny: 2 runs (2 finished)" in proc.stderr
    assert sorted(p.stem for p in (out / "runs").glob("*.h5")) == sorted(NAMES[2:])
    for name in NAMES[2:]:
        left, right = _content(folder / "local" / "runs" / f"{name}.h5"), _content(out / "runs" / f"{name}.h5")
        assert all(np.array_equal(left[k], right[k], equal_nan=left[k].dtype.kind == "f") for k in left), name
    assert [r["name"] for r in json.loads((out / "index.json").read_text())["runs"]] == NAMES  # the whole plan
    proc = run_cli_in_process(
        "sweep", str(spec), "--only", "method.use_integral=false", "--only", "seed=1", "--out", str(out), "--dry-run"
    )
    assert proc.returncode == 0 and "1 runs (of 4)" in proc.stdout and NAMES[3] in proc.stdout


@pytest.mark.parametrize(
    ("only", "needle"),
    [("seed=7", "seed has no value 7; it has 0, 1"), ("sed=1", "no axis 'sed'"), ("seed", "AXIS=VALUE")],
)
def test_a_bad_only_is_one_usage_error(local_sweep, only, needle):
    folder, spec, _ = local_sweep
    proc = run_cli_in_process("sweep", str(spec), "--only", only, "--out", str(folder / "bad-only"), cwd=folder)
    _assert_clean_failure(proc, needle)
    assert not (folder / "bad-only").exists()


def test_dry_run_lists_the_runs_and_their_state(local_sweep):
    folder, spec, _ = local_sweep
    proc = run_cli_in_process("sweep", str(spec), "--out", str(folder / "local"), "--dry-run")
    assert proc.returncode == 0, proc.stderr
    assert all(name in proc.stdout for name in NAMES) and proc.stdout.count("done") == 4


def test_summarize_a_sweep_folder_per_axis_value(local_sweep, tmp_path):
    folder, _, _ = local_sweep
    out = folder / "local"
    proc = run_cli_in_process(
        "summarize", str(out), "--out", str(tmp_path / "s.json"), "--plot", str(tmp_path / "s.png")
    )
    assert proc.returncode == 0, proc.stderr
    assert "seed (run.seed)" in proc.stdout and "method.use_integral" in proc.stdout
    assert "n=6" in proc.stdout and "n=12" in proc.stdout and "+-" in proc.stdout
    assert (tmp_path / "s.png").stat().st_size > 10_000
    data = json.loads((tmp_path / "s.json").read_text())
    assert data["n_runs"] == 4 and data["missing"] == {} and data["targets"] == "grid137"

    def mean_error(name: str, n: int) -> float:
        with h5py.File(out / "runs" / f"{name}.h5") as f:
            return float(np.mean(f[f"evaluations/grid137@{n}/error"][:]))

    for axis, position in (("seed", 0), ("method.use_integral", 1)):
        rows = data["axes"][axis]
        assert [r["label"] for r in rows] == (["0", "1"] if axis == "seed" else ["true", "false"])
        for row in rows:
            names = [n for n in NAMES if n.split(",")[position].endswith(f"={row['label']}")]
            assert row["runs"] == names and row["n_runs"] == 2
            assert row["curve"]["n"] == [6, 12]
            for i, n in enumerate((6, 12)):
                values = np.array([mean_error(name, n) for name in names])
                assert row["curve"]["mean_error"]["mean"][i] == pytest.approx(values.mean(), rel=1e-12)
                assert row["curve"]["mean_error"]["std"][i] == pytest.approx(values.std(), rel=1e-9, abs=1e-15)
            final = np.array([mean_error(name, BUDGET) for name in names])
            assert row["final"]["mean_error"]["mean"] == pytest.approx(final.mean(), rel=1e-12)
    as_json = run_cli_in_process("summarize", str(out), "--json")
    assert json.loads(as_json.stdout)["axes"] == data["axes"]


def test_aiml_help_imports_no_dask():
    code = (
        "import sys\nfrom aiml.cli.main import invoke\nfrom aiml.cli.plugin_commands import add_plugin_commands\n"
        "add_plugin_commands()\ninvoke(['--help'])\ninvoke(['sweep', '--help'])\n"
        "print('LOADED', [m for m in ('dask', 'distributed', 'torch', 'numpy') if m in sys.modules], file=sys.stderr)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert "LOADED []" in proc.stderr, proc.stderr
    assert "--executor" in proc.stdout and "--scheduler" in proc.stdout


def test_the_example_spec_plans_four_small_runs(tmp_path):
    from aiml.running.sweep.runner import prepare

    sweep = prepare(Path(__file__).parents[2] / "examples" / "planar-sweep.toml", tmp_path / "example")
    assert [t.name for t in sweep.tasks] == [
        "seed=0,explorer=expansion",
        "seed=0,explorer=random-box",
        "seed=1,explorer=expansion",
        "seed=1,explorer=random-box",
    ]
    assert {t.budget for t in sweep.tasks} == {30} and set(sweep.states.values()) == {"new"}
    config = sweep.tasks[3].config
    assert config["run"]["eval_every"] == 10 and config["run"]["torch_threads"] == 1
    assert config["method"]["beta"] == 2.0  # from examples/planar-arm.toml, the base
    assert not (tmp_path / "example").exists()
