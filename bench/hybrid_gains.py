"""Disturbance rejection of sim-arm's lambda feedback (6.5) for several gains, with the exact ``lambda*``.

For commands near the thesis's ``u0`` (seeded, ``u0 + 0.06 N(0, 1)``, clipped, settled ones kept) the arm
holds the closed loop at its equilibrium; a force pulse at the hand (``--force`` N for ``--duration`` s, from
0.1 s) in each of 4 directions (+x, +y, -x, -y) disturbs it. ``lambda*`` is the true ``l_CE`` of the
open-loop equilibrium, so every gain holds the same point and only the feedback's dynamics differ.
Reported per gain (mean over commands and directions): the peak deviation ``max ||x(t) - x(0)||`` (mm),
its integral over time from the pulse start (mm s), the recovery time (s, back within 1 mm to stay), and
in how many cases each is below the open loop's. All in simulated time.

Run: ``.venv/bin/python bench/hybrid_gains.py [--commands 6] [--force 10] [--out docs/results/hybrid_gains.json]``
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from aiml.analysis.experiments.hybrid import DIRECTIONS, PULSE_START, deviation, recovery_time
from aiml.protocols import PluginContext
from aiml_std.plants.sim_arm.plant import SimArm
from aiml_std.plants.sim_arm.simulate import U0

#: (K_p, K_d): open loop, the thesis's gains (6.11), K_d of the other sign, P alone, a larger K_p (6.42), a high K_p.
GAINS = ((0.0, 0.0), (0.1, 0.05), (0.1, -0.05), (0.1, 0.0), (0.3, 0.05), (1.0, 0.0))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--commands", type=int, default=6)
    parser.add_argument("--force", type=float, default=10.0, help="pulse magnitude (N)")
    parser.add_argument("--duration", type=float, default=0.1, help="pulse duration (s)")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    arm = SimArm(SimArm.Config(workers=1), PluginContext(rng=np.random.default_rng(0)))
    rng = np.random.default_rng(args.seed)
    commands = np.clip(np.array(U0) + 0.06 * rng.standard_normal((args.commands, 6)), 0.0, 1.0)
    outcomes = arm.apply_batch(commands)
    kept = [(u, o) for u, o in zip(commands, outcomes, strict=True) if o.settled]
    end = PULSE_START + args.duration
    measured: dict[tuple[float, float], list[tuple[float, float, float]]] = {g: [] for g in GAINS}
    for u, outcome in kept:
        for force in DIRECTIONS * args.force:
            for kp, kd in GAINS:
                lam = outcome.extras["l_ce"] if kp or kd else None
                tr = arm.hold_with_feedback(u, lam, kp, kd, None, force, PULSE_START, args.duration)
                peak, area = deviation(tr, PULSE_START)
                measured[(kp, kd)].append((peak, area, recovery_time(tr.t, tr.x, tr.outcome.x, end, 1e-3)))
    base = np.array(measured[GAINS[0]])
    rows = []
    print(f"{len(kept)} commands x 4 directions, {args.force:g} N for {args.duration:g} s")
    print("   K_p    K_d   peak mm   integral mm s   recovery s   below open loop (peak / integral / recovery)")
    for (kp, kd), values in measured.items():
        v = np.array(values)
        below = (v < base).mean(axis=0) if (kp or kd) else np.zeros(3)
        row = {
            "kp": kp,
            "kd": kd,
            "peak_mm": 1000 * float(v[:, 0].mean()),
            "integral_mm_s": 1000 * float(v[:, 1].mean()),
            "recovery_s": float(np.nanmean(v[:, 2])),
            "fraction_below_open_loop": below.tolist(),
        }
        rows.append(row)
        print(
            f"{kp:6.2f} {kd:6.2f} {row['peak_mm']:9.2f} {row['integral_mm_s']:15.2f} {row['recovery_s']:12.3f}"
            f"   {below[0]:.2f} / {below[1]:.2f} / {below[2]:.2f}"
        )
    if args.out is not None:
        config = {"commands": len(kept), "force_N": args.force, "duration_s": args.duration, "seed": args.seed}
        args.out.write_text(json.dumps({"config": config, "gains": rows}, indent=2) + "\n")


if __name__ == "__main__":
    main()
