"""Shared fixtures: small, fast settings of the method for tests."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

FAST = {"method": {"n_noisy": 5, "integral_grid": 15, "explore_grid": 40, "epochs": 20}}
#: FAST as CLI options, for tests that run `aiml explore` as a user does.
FAST_SETS = [arg for key, value in FAST["method"].items() for arg in ("--set", f"method.{key}={value}")]


@pytest.fixture(autouse=True)
def no_signal_handler_left_behind():
    """A test (or the code it runs in this process) must restore SIGINT/SIGTERM as it found them:
    a leftover handler silently changes what Ctrl-C does in every later test."""
    import signal

    before = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    yield
    after = {sig: signal.getsignal(sig) for sig in before}
    changed = {sig.name: (before[sig], after[sig]) for sig in before if after[sig] != before[sig]}
    for sig in before:
        signal.signal(sig, before[sig])  # so that one leak fails one test, not all later ones
    assert not changed, f"signal handlers left behind: {changed}"


@pytest.fixture
def fast_raw():
    """A raw config for a short planar-arm run."""
    import copy

    return copy.deepcopy({**FAST, "plant": {"name": "planar-arm"}, "run": {"budget": 12, "seed": 3}})


def load_bench_script(name: str):
    """``bench/NAME.py`` imported as a module (the bench scripts are not a package), for unit tests of its functions."""
    import importlib.util

    path = Path(__file__).parents[1] / "bench" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def run_cli(*args: str, cwd: Path | None = None, timeout: float = 300) -> subprocess.CompletedProcess:
    """Run the aiml CLI in a subprocess (the way a user does)."""
    env = {**os.environ, "COLUMNS": "200"}
    env.pop("AIML_DEBUG", None)
    return subprocess.run(
        [sys.executable, "-m", "aiml.cli.main", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        env=env,
        timeout=timeout,
    )


def assert_clean_failure(proc: subprocess.CompletedProcess, *needles: str) -> None:
    """The CLI's refusal of bad input: exit 2, one line on stderr naming every needle, no traceback."""
    assert proc.returncode == 2, (proc.returncode, proc.stdout, proc.stderr)
    lines = [line for line in proc.stderr.strip().splitlines() if line.strip()]
    assert len(lines) == 1, proc.stderr
    for needle in needles:
        assert needle in lines[0], lines[0]
    assert "Traceback" not in proc.stderr


def run_cli_in_process(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    """The CLI's own entry function (``aiml.cli.main.invoke``) in this process: the same funnel and
    exit codes as :func:`run_cli`, without a new interpreter per case (for tables of bad input)."""
    import contextlib
    import io

    from aiml.cli.app import STATE
    from aiml.cli.main import invoke

    out, err = io.StringIO(), io.StringIO()
    previous_dir, previous_columns = Path.cwd(), os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = "200"
    try:
        if cwd is not None:
            os.chdir(cwd)
        STATE["debug"] = False
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            code = invoke(list(args))
    finally:
        os.chdir(previous_dir)
        if previous_columns is None:
            os.environ.pop("COLUMNS", None)
        else:
            os.environ["COLUMNS"] = previous_columns
    return subprocess.CompletedProcess(["aiml", *args], code, out.getvalue(), err.getvalue())


SHORT_SIM_ARM = {
    "plant": {"name": "sim-arm", "workers": 2},
    "method": {"n_noisy": 6, "integral_grid": 15, "explore_grid": 40, "epochs": 15},
    "run": {"budget": 30, "seed": 0, "snapshot_every": 10},
}


@pytest.fixture(scope="session")
def sim_arm_run(tmp_path_factory):
    """A 30-point sim-arm run (checkpoints kept at 10, 20, 30); copy it before writing to it."""
    import copy

    from aiml.running.assemble import resolve
    from aiml.running.session import create, explore

    path = tmp_path_factory.mktemp("sim-arm-run") / "run.h5"
    session = create(resolve(copy.deepcopy(SHORT_SIM_ARM)), path)
    try:
        explore(session)
    finally:
        session.close()
    return path


def wait_for_rows(proc: subprocess.Popen, path: Path, rows: int, timeout_s: float = 300.0) -> None:
    """Wait until the run file that ``proc`` writes shows ``rows`` committed rows (or ``proc`` has ended,
    or ``timeout_s`` passed: only a hung subprocess gets there, and the caller's assertion says so)."""
    import time

    from aiml.store.runfile import RunFile, RunFileError

    deadline = time.monotonic() + timeout_s
    while proc.poll() is None and time.monotonic() < deadline:
        if path.exists():
            try:
                with RunFile.open(path) as run:  # readers take no lock: the run goes on meanwhile
                    if run.n_rows >= rows:
                        return
            except (RunFileError, OSError, KeyError):
                pass  # created but not yet initialised, or caught mid-write: look again
        time.sleep(0.01)


def explore_then_kill(args: list[str], path: Path, after_rows: int, extra_s: float = 0.0) -> bool:
    """Start `aiml explore --out PATH ARGS` in a subprocess, wait until its run file shows ``after_rows``
    committed rows, then ``extra_s`` seconds more (to land at varying moments of a point or batch), and
    SIGKILL it: the crash the resume tests recover from.

    The kill is keyed to the run's progress, not to wall-clock time, so a loaded or an idle machine
    moves it by at most the reaction time of the poll. Returns whether the SIGKILL ended the process
    (False: it had finished first, and nothing was interrupted).
    """
    import signal
    import time

    proc = subprocess.Popen(
        [sys.executable, "-m", "aiml.cli.main", "explore", "--out", str(path), *args],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        wait_for_rows(proc, path, after_rows)
        if extra_s > 0:
            time.sleep(extra_s)
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait()
    return proc.returncode == -signal.SIGKILL


def kill_mid_run(args: list[str], path: Path, after_rows: int, extra_s: float, attempts: int = 6) -> None:
    """:func:`explore_then_kill` until a kill lands before the run ends (each retry halves ``after_rows``
    and drops ``extra_s``), so that a test of the recovery always has something to recover from."""
    for _ in range(attempts):
        path.unlink(missing_ok=True)
        if explore_then_kill(args, path, after_rows, extra_s):
            return
        after_rows, extra_s = max(1, after_rows // 2), 0.0
    raise AssertionError(f"every one of {attempts} SIGKILLs came after `aiml explore {' '.join(args)}` had finished")
