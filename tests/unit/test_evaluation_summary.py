"""The evaluation summary splits the targets at the certainty c: inside X~_c and outside it."""

from __future__ import annotations

import numpy as np

from aiml.analysis.evaluate import split_text, summarise


def result(error: list[float], estimate: list[float]) -> dict[str, np.ndarray]:
    err, est = np.array(error), np.array(estimate)
    return {"error": err, "estimate": est, "bound_holds": est >= err, "settled": np.ones(len(err), bool)}


def test_the_split_counts_and_averages_each_side_of_c():
    summary = summarise(result([0.001, 0.003, 0.05, 0.02], [0.002, 0.019, 4.5, 0.021]), certainty=0.02)
    assert summary["inside_xc_targets"] == 2
    assert np.isclose(summary["inside_xc_mean_error"], 0.002)
    assert np.isclose(summary["outside_xc_mean_error"], 0.035)
    # the median is not carried off by the one target whose estimate is metres
    assert np.isclose(summary["median_estimate"], 0.02) and summary["mean_estimate"] > 1
    assert split_text(summary, 1000, "mm") == "2 inside X~_c at 2.00 mm, 2 outside at 35.00 mm"


def test_an_empty_side_has_no_mean_and_says_none():
    summary = summarise(result([0.001, 0.002], [0.005, 0.006]), certainty=0.02)
    assert summary["inside_xc_targets"] == 2 and summary["outside_xc_mean_error"] is None
    assert split_text(summary, 1000, "mm").endswith("none outside")


def test_without_c_there_is_no_split():
    summary = summarise(result([0.001], [0.005]))
    assert "inside_xc_targets" not in summary and split_text(summary, 1000, "mm") == ""
