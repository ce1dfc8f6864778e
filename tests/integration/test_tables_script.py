"""bench/tables.py: the thesis's tables from a sweep with a variant axis, also merged from an earlier JSON."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

from tests.conftest import FAST, run_cli_in_process

ROOT = Path(__file__).parents[2]
SCRIPT = [sys.executable, str(ROOT / "bench" / "tables.py")]


def _tables(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([*SCRIPT, *args], capture_output=True, text=True, cwd=ROOT)


def test_a_table_from_a_sweep_and_the_same_table_from_its_json_plus_part_of_the_runs(tmp_path):
    method = "\n".join(f"{key} = {value}" for key, value in FAST["method"].items())
    spec = tmp_path / "tables.toml"
    spec.write_text(
        textwrap.dedent(
            """
            [sweep]
            name = "tiny-tables"
            budget = 10
            [base.plant]
            name = "planar-arm"
            [base.run]
            eval_every = 10
            [base.method]
            """
        )
        + method
        + textwrap.dedent(
            """
            [axes]
            seed = [0, 1]
            [variants.proposed-trust-region]
            explorer.name = "fill-distance"
            [variants.random-box]
            explorer.name = "random-box"
            """
        )
    )
    sweep = tmp_path / "sweep"
    proc = run_cli_in_process("sweep", str(spec), "--out", str(sweep), "--workers", "1", "-q", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    full = _tables(str(sweep), "--out", str(tmp_path / "full.json"))
    assert full.returncode == 0, full.stderr
    table = json.loads((tmp_path / "full.json").read_text())
    rows = {row["variant"]: row for row in table["rows"]}
    assert table["at"] == 10 and set(rows["random-box"]["per_seed"]) == {"0", "1"}
    assert "| proposed-trust-region | 6.1 |" in full.stdout and "| 2 |" in full.stdout
    assert [o["better"] for o in table["orderings"]] == ["proposed-trust-region"]  # the one pair both ran
    # seed 1's files gone (another session's): its values come from the JSON, seed 0's from the runs
    for run in (sweep / "runs").glob("seed=1,*.h5"):
        run.unlink()
    merged = _tables(str(tmp_path / "full.json"), str(sweep), "--at", "10", "--out", str(tmp_path / "merged.json"))
    assert merged.returncode == 0, merged.stderr
    assert json.loads((tmp_path / "merged.json").read_text())["rows"] == table["rows"]
    assert merged.stdout.splitlines()[:-1] == full.stdout.splitlines()[:-1]  # the same table (but "wrote ...")
    wrong = _tables(str(tmp_path / "full.json"), "--at", "20")
    assert wrong.returncode != 0 and "its values are at n = 10, not 20" in wrong.stderr
    shutil.rmtree(sweep / "runs")
    assert _tables(str(tmp_path / "full.json")).returncode != 0  # a JSON alone needs --at
