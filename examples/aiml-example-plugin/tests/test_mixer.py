"""The example plugin's own tests: the conformance check, discovery, and a short run."""

import numpy as np

from aiml.running import registry
from aiml.testing import check_plant
from aiml_example.mixer import MixerPlant


def test_mixer_passes_the_plant_conformance_check():
    check_plant(MixerPlant)


def test_mixer_is_found_through_its_entry_point():
    assert registry.load("plant", "example-mixer") is MixerPlant
    assert registry.resolve("plant", "example-mixer").distribution == "aiml-example-plugin"


def test_short_exploration_learns_something(tmp_path):
    from aiml.analysis.evaluate import reach
    from aiml.running.assemble import resolve
    from aiml.running.session import create, explore

    resolved = resolve(
        {
            "plant": {"name": "example-mixer"},
            "run": {"budget": 40, "seed": 1},
            "method": {"n_noisy": 5, "integral_grid": 15, "explore_grid": 30},
        }
    )
    session = create(resolved, tmp_path / "mixer.h5")
    try:
        explore(session)
        targets = np.array([[0.02, 0.0], [0.0, -0.02], [-0.03, 0.01]])
        result = reach(
            session.plugins.plant, session.plugins.inverse, session.plugins.forward, targets, session.learner.bound
        )
    finally:
        session.close()
    assert np.mean(result["error"]) < 0.01  # 1 cm on a 20 cm wide workspace after 40 points


def test_the_plugin_adds_a_cli_sub_command_through_its_entry_point():
    import subprocess
    import sys

    def aiml(*args):
        return subprocess.run(
            [sys.executable, "-m", "aiml.cli.main", *args], capture_output=True, text=True, timeout=120
        )

    proc = aiml("example", "apply", "0.5,0.5,0.5,0.5")
    assert proc.returncode == 0, proc.stderr
    assert [float(v) for v in proc.stdout.split()] == [0.0, 0.0]  # the mixer's centre maps to the origin
    proc = aiml("example", "apply", "0.5,0.5,1.5,0.5")
    assert proc.returncode == 2 and "[0, 1]" in proc.stderr
    assert "example" in aiml("--help").stdout
