"""bench/expansion_gains.py: per window, the expansion steps' made gain against the gain they were chosen for."""

from __future__ import annotations

import numpy as np

from tests.conftest import load_bench_script


def _module():
    return load_bench_script("expansion_gains")


def test_made_and_predicted_gains_of_the_expansion_rows_only():
    gains = _module()
    x = np.array([[0.0, 0.0], [0.1, 0.0], [0.1, 0.05], [9.0, 9.0], [0.0, 0.01]])
    target = np.array([[0.0, 0.0], [0.1, 0.0], [0.1, 0.3], [0.0, 0.4], [0.0, 0.02]])
    phase = np.array([0, 2, 3, 3, 3])  # rows 2-4 are command proposals
    in_data = np.array([True, True, True, False, True])  # row 3 did not settle
    window = gains.window_gains(x, target, phase, in_data, 0, 5, novel=0.02)
    # made: 0.05 (row 2), 0 (unsettled), 0.01 (row 4); predicted: 0.3, 0.4 (from rows 0-2), 0.02
    assert window["steps"] == 3
    assert window["novel"] == round(1 / 3, 3)
    assert window["made_gain_median_mm"] == 10.0
    assert window["predicted_gain_median_mm"] == 300.0
    assert gains.window_gains(x, target, phase, in_data, 0, 2, novel=0.02) == {"rows": [0, 2], "steps": 0}
