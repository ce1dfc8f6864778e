"""Branch a run at one of its checkpoints with changed settings, to continue with ``aiml resume``.

A change to exploration that matters only late in a run (issue 8: what happens after 300 points)
can be measured from a common prefix: every branch shares the run's first N rows bit for bit,
so a difference after N is the change's, not a different start. The copy keeps the rows, the
checkpoints and the evaluations up to N, and stores the changed settings in its config; `aiml
resume BRANCH.h5 --budget B` then continues it under them.

Usage: ``python bench/branch_run.py RUN.h5 BRANCH.h5 --at N [--set section.field=JSON ...]``, e.g.
``--set explorer.share_stalled=0.75``. Values are JSON (``true``, ``0.5``, ``"lower-bound"``). A
change the run's plugins do not accept fails at the resume, with the config's own error.
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path


def branch(source: Path, target: Path, at: int, settings: dict[str, object]) -> None:
    """Copy ``source`` to ``target`` truncated to checkpoint ``at``, with ``settings`` (``section.field``) changed."""
    from aiml.store.runfile import RunFile

    if target.exists():
        raise SystemExit(f"{target} exists; remove it first")
    with RunFile.open(source) as run:
        if at not in run.checkpoints():
            raise SystemExit(f"{source} keeps no checkpoint at {at} points; it has {run.checkpoints()}")
    shutil.copyfile(source, target)
    with RunFile.open(target, writable=True) as run:
        for n in run.checkpoints():
            if n > at:
                del run.h5["checkpoints"][f"{n:08d}"]
        for name in list(run.h5["evaluations"]):
            if "@" in name and int(name.rsplit("@", 1)[1]) > at:  # learning-curve points after the branch
                del run.h5["evaluations"][name]
        run.truncate(at)
        config = run.config
        for key, value in settings.items():
            section, field = key.split(".", 1)
            config.setdefault(section, {})[field] = value
        run.set_config(config)
        run.set_status("interrupted")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("source", type=Path)
    parser.add_argument("target", type=Path)
    parser.add_argument("--at", type=int, required=True, help="checkpoint (number of rows) to branch at")
    parser.add_argument("--set", action="append", default=[], metavar="section.field=JSON")
    args = parser.parse_args()
    settings = {}
    for item in args.set:
        key, _, value = item.partition("=")
        if "." not in key or not value:
            parser.error(f"--set {item!r}: expected section.field=JSON")
        settings[key] = json.loads(value)
    branch(args.source, args.target, args.at, settings)
    print(f"{args.target}: {args.source.name} at {args.at} rows, changed {settings or 'nothing'}")


if __name__ == "__main__":
    main()
