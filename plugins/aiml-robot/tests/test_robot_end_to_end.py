"""End to end: `aiml robot emulate` in its own process, `aiml explore --plant pneumatic` over the pty,
`aiml evaluate` on 20 joint-angle targets; the run file holds the link counters.

The emulator runs in lockstep (simulated time advanced by the plant's reads) and the host waits up
to 0.25 s for a reply, 7 times, so CPU load slows the test down but does not change what it measures
(a dropped reply costs one timeout: with 1 % drops about 90 of them, the largest part of the test's time).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import numpy as np
import pytest

CONNECTION = ["--set", "plant.time_scale=1000", "--set", "plant.reply_timeout_s=0.25", "--set", "plant.retries=6"]
#: small learner grids: this test is about the link and the files, not the method (60 points with the
#: robot's own n_noisy = 50 took 80 s of learner time); the robot's preset is tested in test_robot_plant.
SMALL_LEARNER = ["--set", "method.n_noisy=5", "--set", "method.integral_grid=15", "--set", "method.explore_grid=40"]


def _aiml(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    env = {**os.environ, "COLUMNS": "200"}
    return subprocess.run(
        [sys.executable, "-m", "aiml.cli.main", *args], capture_output=True, text=True, timeout=timeout, env=env
    )


@pytest.fixture
def emulator():
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "aiml.cli.main",
            "robot",
            "emulate",
            "--clock",
            "lockstep",
            "--faults",
            "corrupt=1,drop=1",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    path = proc.stdout.readline().strip()
    assert path.startswith("/dev/"), proc.stderr.read() if proc.poll() is not None else path
    yield path
    proc.terminate()
    proc.wait(timeout=10)


def test_explore_and_evaluate_the_emulated_robot_over_a_pty(emulator, tmp_path):
    run = tmp_path / "robot.h5"
    start = time.time()
    proc = _aiml(
        "explore",
        "--plant",
        "pneumatic",
        "--set",
        f"plant.port={emulator}",
        *CONNECTION,
        *SMALL_LEARNER,
        "--budget",
        "60",
        "--out",
        str(run),
        "--quiet",
    )
    assert proc.returncode == 0, proc.stderr
    explore_s = time.time() - start
    from aiml.store.runfile import RunFile

    with RunFile.open(run) as store:
        samples = store.samples()
        counters = store.plant_diagnostics()
        config = store.config
    assert len(samples["u"]) == 60 and samples["settled"].mean() > 0.9
    assert counters["plant_points"] >= 60 and counters["frames_sent"] > 60  # the link counters are kept
    assert counters["link_errors"] == 0 and counters["reconnects"] == 0
    assert config["method"]["n_noisy"] == 5  # the --set reached the run file's resolved config ...
    assert config["method"]["beta_explore"] == 1.0  # ... over the robot's own preset (the thesis's robot)
    # 20 targets that the robot surely reaches: postures of the data, spread by farthest-point sampling
    x = samples["x"][samples["in_data"]]
    chosen = [int(np.argmin(np.linalg.norm(x - np.median(x, axis=0), axis=1)))]
    while len(chosen) < 20:
        chosen.append(int(np.argmax(np.min(np.linalg.norm(x[:, None] - x[chosen][None], axis=2), axis=1))))
    targets = tmp_path / "targets.npy"
    np.save(targets, x[chosen])
    proc = _aiml("evaluate", str(run), "--targets", str(targets), "--json")
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)
    assert summary["n_targets"] == 20 and summary["units"] == "rad"
    assert summary["plant_diagnostics"]["plant_points"] >= 20  # the evaluation's own link counters (a new plant)
    assert np.degrees(summary["median_error"]) < 5.0  # the learned inverse reaches its own data's postures
    print(f"explore 60 points: {explore_s:.0f} s; mean error {np.degrees(summary['mean_error']):.2f} deg")
