"""``aiml report``: every promised figure is a valid, non-blank PNG, and index.html shows them in a browser."""

from __future__ import annotations

import json
import re
import shutil
import subprocess

import matplotlib.pyplot as plt
import numpy as np
import pytest

from aiml.analysis.report.html import CAPTIONS
from aiml.store.runfile import RunFile
from tests.conftest import run_cli, run_cli_in_process

#: one xdist worker runs this module, so its module-scoped fixture is built once (`make test` runs -n 2)
pytestmark = pytest.mark.xdist_group("report")

SHORT_SIM_ARM = [
    "--set",
    "method.n_noisy=6",
    "--set",
    "method.integral_grid=15",
    "--set",
    "method.explore_grid=40",
    "--set",
    "method.epochs=15",
    "--set",
    "run.snapshot_every=6",
    "--set",
    "plant.workers=2",
]


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    """A 24-point sim-arm run with a learning curve every 12 points, and its report."""
    folder = tmp_path_factory.mktemp("report")
    run = folder / "run.h5"
    proc = run_cli(
        "explore",
        "--plant",
        "sim-arm",
        "--budget",
        "24",
        "--eval-every",
        "12",
        *SHORT_SIM_ARM,
        "--out",
        str(run),
        "--quiet",
        timeout=900,
    )
    assert proc.returncode == 0, proc.stderr
    proc = run_cli(
        "report", str(run), "--out", str(folder / "report"), "--grid", "60", "--snapshots", "4", "--json", timeout=900
    )
    assert proc.returncode == 0, proc.stderr
    return run, folder / "report", json.loads(proc.stdout)


def test_every_promised_figure_is_a_non_blank_png(report):
    _, folder, summary = report
    assert set(summary["figures"]) == set(CAPTIONS)  # sim-arm has antagonistic pairs and a true set
    for name in CAPTIONS:
        path = folder / f"{name}.png"
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
        image = plt.imread(path)[..., :3]
        assert image.shape[0] > 200 and image.shape[1] > 300, name
        ink = np.mean(np.any(image < 0.9, axis=-1))  # share of pixels that are not (near) white
        assert 0.02 < ink < 0.98, (name, ink)
        assert image.std() > 0.05, name


def test_summary_and_stored_evaluations(report):
    run, folder, summary = report
    assert summary["n_points"] == 24 and summary["n_targets"] == 137 and summary["units"] == "m"
    assert 0.0 <= summary["coverage_of_true_set"] <= 1.0
    assert summary["xc_cells_farther_than_c_from_true_set"] == 0  # Thm 5.27 on the drawn grid
    with RunFile.open(run) as store:
        assert {"grid137@12", "grid137@24"} <= set(store.evaluations())  # from --eval-every: reused, not redone
    page = (folder / "index.html").read_text()
    for name in CAPTIONS:
        assert f'src="{name}.png"' in page


def test_report_of_a_missing_run_file_is_a_usage_error(tmp_path):
    proc = run_cli_in_process("report", str(tmp_path / "nothing.h5"))
    assert proc.returncode == 2 and "does not exist" in proc.stderr


CHECK_SCRIPT = """<script>
window.addEventListener("load", () => {
  const images = Array.from(document.images);
  const ok = images.filter(i => i.complete && i.naturalWidth > 0).length;
  const div = document.createElement("div");
  div.id = "image-check";
  div.textContent = `loaded ${ok} of ${images.length}`;
  document.body.appendChild(div);
});
</script></body>"""


def test_index_html_renders_in_headless_chromium_with_every_image_loaded(report, tmp_path):
    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    if browser is None:
        pytest.skip("chromium is not installed (Debian package `chromium`; `make browser` installs it)")
    _, folder, _ = report
    page = (folder / "index.html").read_text().replace("</body>", CHECK_SCRIPT)
    check = folder / "check.html"
    check.write_text(page)
    proc = subprocess.run(
        [
            browser,
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--virtual-time-budget=10000",
            "--dump-dom",
            check.as_uri(),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    match = re.search(r"loaded (\d+) of (\d+)", proc.stdout)
    assert match, proc.stderr[-2000:]
    loaded, total = int(match.group(1)), int(match.group(2))
    assert total == len(CAPTIONS) and loaded == total
