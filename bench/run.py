"""`make bench`: learner time per iteration and end-to-end run time, written to bench/results.json.

    python bench/run.py --out bench/results.json [--max-n 1200]

1. End-to-end: a 300-point planar-arm run with default settings (wall time, file size).
2. sim-arm: seconds per equilibrium on one core, equilibria per second batched on all cores.
3. Learner time per iteration (forward update + X_c estimate + 30 epochs of training +
   exploration on the 100x100 grid), read from the ``learner_s`` metric of a real
   planar-arm run with the thesis's settings, as the median over the 21 iterations
   around n = 100, 300, 600, 1200; and a breakdown of one iteration at the largest n.
5. ``sim_arm_run`` (``--only sim-arm-run``, not in the default set: about 40 min): a 1200-point sim-arm
   run with the defaults, ``run.batch = 1`` (the thesis's loop, the baseline) and ``4`` in the same
   bench, on all cores; wall times (evaluation excluded), their ratio, and the grid137 error at the end.
4. ``learner_state``: one learner iteration on a prepared state of n planar-arm points (random
   commands, thesis settings; minutes instead of a 1200-point run), on the CPU and, where torch sees
   a CUDA device, on the GPU (the "gpu" entry says when there is none). ``--only state`` runs it alone.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np


def run(budget: int, path: Path, seed: int = 0) -> float:
    from aiml.running.assemble import resolve
    from aiml.running.session import create, explore

    session = create(resolve({"plant": {"name": "planar-arm"}, "run": {"budget": budget, "seed": seed}}), path)
    start = time.perf_counter()
    try:
        explore(session)
    finally:
        session.close()
    return time.perf_counter() - start


def sim_arm(samples: int = 40) -> dict[str, float]:
    """Seconds per sim-arm equilibrium on one core, and equilibria per second batched on all cores."""
    from aiml.protocols import PluginContext
    from aiml_std.plants.sim_arm.plant import SimArm

    rng = np.random.default_rng(0)
    commands = rng.random((samples, 6))
    single = SimArm(SimArm.Config(workers=1, start="rest"), PluginContext(rng=rng))
    start = time.perf_counter()
    for u in commands[: samples // 2]:
        single.apply(u)
    per_eq = (time.perf_counter() - start) / (samples // 2)
    single.close()
    batched = SimArm(SimArm.Config(), PluginContext(rng=rng))
    batched.apply_batch(commands[:4])  # start the pool
    many = rng.random((samples * 4, 6))
    start = time.perf_counter()
    outcomes = batched.apply_batch(many)
    rate = len(many) / (time.perf_counter() - start)
    batched.close()
    return {
        "seconds_per_equilibrium_one_core": per_eq,
        "equilibria_per_second_batched": rate,
        "workers": batched.workers,
        "settled_fraction": float(np.mean([o.settled for o in outcomes])),
        "target_equilibria_per_second": 20.0,
    }


def breakdown(path: Path) -> dict[str, float]:
    """Time the parts of one more iteration on the final state of a run."""
    import torch

    from aiml.method.estimate import as_tensor
    from aiml.method.objective import InverseObjective, training_points
    from aiml.running.session import reopen

    session = reopen(path, writable=False)
    try:
        learner, plugins = session.learner, session.plugins
        t0 = time.perf_counter()
        proposal = learner.propose()
        t1 = time.perf_counter()
        outcome = plugins.plant.apply(proposal.u)
        t2 = time.perf_counter()
        plugins.forward.add(proposal.u, outcome.x)
        plugins.forward.prepare()
        t3 = time.perf_counter()
        reachable = learner.estimate_reachable(learner.integral_grid)
        t4 = time.perf_counter()
        points = training_points(learner.integral_grid, reachable, np.asarray(learner.data_x), True)
        objective = InverseObjective(plugins.forward, learner.bound, learner.method.eta, learner.d)
        plugins.inverse.train(objective, as_tensor(points), learner.method.epochs)
        t5 = time.perf_counter()
        return {
            "n": plugins.forward.n,
            "training_points": len(points),
            "explore_s": t1 - t0,
            "plant_s": t2 - t1,
            "forward_update_s": t3 - t2,
            "reachable_estimate_s": t4 - t3,
            "training_s": t5 - t4,
            "total_learner_s": (t1 - t0) + (t5 - t2),
            "torch_threads": torch.get_num_threads(),
        }
    finally:
        session.close()


def learner_state(n: int, device: str, repeats: int = 3) -> dict[str, float]:
    """Seconds of one learner iteration (propose + tell) at ``n`` planar-arm points on ``device``.

    The state: ``n - 1`` random commands in the limits and their outcomes, told to the forward model
    directly; then ``repeats`` ordinary iterations (the first warms up caches and, on a GPU, kernels),
    of which the median is reported, with the share of the inverse's training in it.
    """
    import torch
    from prepared_state import prepared_learner

    learner, plugins, _ = prepared_learner(n, device, repeats)
    totals, trainings = [], []
    for _ in range(repeats + 1):
        if device.startswith("cuda"):
            torch.cuda.synchronize()
        proposal = learner.propose()
        outcome = plugins.plant.apply(proposal.u)
        update = learner.tell(proposal.u, proposal.target, outcome)
        if device.startswith("cuda"):
            torch.cuda.synchronize()
        totals.append(proposal.seconds + update.seconds)
        trainings.append(update.seconds)
    plugins.plant.close()
    return {
        "n": n,
        "device": device,
        "learner_s_median": float(np.median(totals[1:])),
        "tell_s_median": float(np.median(trainings[1:])),
        "training_points": int(update.n_xc + update.n),
        "torch_threads": torch.get_num_threads(),
    }


def sim_arm_run(budget: int, batches: tuple[int, ...] = (1, 4)) -> dict:
    """Wall time of a ``budget``-point sim-arm run with the defaults per ``run.batch``, and the final error."""
    from aiml.running.assemble import resolve
    from aiml.running.curve import evaluate_and_store
    from aiml.running.session import create, explore

    out: dict = {"budget": budget, "cpus": os.cpu_count(), "by_batch": {}}
    with tempfile.TemporaryDirectory() as tmp:
        for q in batches:
            raw = {"plant": {"name": "sim-arm"}, "run": {"budget": budget, "seed": 0, "batch": q}}
            session = create(resolve(raw), Path(tmp) / f"q{q}.h5")
            try:
                start = time.perf_counter()
                explore(session)
                wall = time.perf_counter() - start
                targets = session.plugins.plant.targets("grid137")
                summary = evaluate_and_store(session, "grid137", targets, during_run=False)
            finally:
                session.close()
            out["by_batch"][str(q)] = {"wall_s": wall, "grid137_mean_error_m": float(summary["mean_error"])}
            print(f"sim-arm {budget} points, batch {q}: {wall / 60:.1f} min, {1000 * summary['mean_error']:.2f} mm")
    base = out["by_batch"].get("1", {}).get("wall_s")
    for entry in out["by_batch"].values():
        entry["wall_ratio_to_batch_1"] = entry["wall_s"] / base if base else None
    out["target_wall_s"] = 20 * 60
    return out


def gpu_section(n: int) -> dict:
    """The learner on CUDA where torch sees a device; otherwise a record that says there is none."""
    import torch

    if not torch.cuda.is_available():
        return {"available": False, "note": "no CUDA device visible to torch on this machine: GPU section skipped"}
    return {"available": True, "name": torch.cuda.get_device_name(0), **learner_state(n, "cuda")}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", type=Path, default=Path("bench/results.json"))
    parser.add_argument("--max-n", type=int, default=1200)
    parser.add_argument(
        "--only", choices=["learner", "sim-arm", "state", "sim-arm-run"], default=None, help="run one part only"
    )
    args = parser.parse_args()
    results: dict = json.loads(args.out.read_text()) if args.out.exists() else {}
    results["machine"] = {
        "cpus": os.cpu_count(),
        "python": platform.python_version(),
        "processor": platform.processor() or platform.machine(),
    }
    if args.only == "sim-arm-run":
        results["sim_arm_run"] = sim_arm_run(args.max_n)
        args.out.write_text(json.dumps(results, indent=2, sort_keys=True))
        return
    if args.only in (None, "state"):
        results["learner_state"] = {"cpu": learner_state(args.max_n, "cpu"), "gpu": gpu_section(args.max_n)}
        print(json.dumps(results["learner_state"], indent=1))
    if args.only == "state":
        args.out.write_text(json.dumps(results, indent=2, sort_keys=True))
        return
    if args.only != "learner":
        results["sim_arm"] = sim_arm()
        print(json.dumps(results["sim_arm"], indent=1))
    if args.only == "sim-arm":
        args.out.write_text(json.dumps(results, indent=2, sort_keys=True))
        return
    with tempfile.TemporaryDirectory() as tmp:
        e2e = Path(tmp) / "e2e.h5"
        seconds = run(300, e2e)
        results["planar_arm_300_points"] = {"wall_s": seconds, "file_mb": e2e.stat().st_size / 1e6}
        print(f"300-point planar-arm run: {seconds:.1f} s")
        long = Path(tmp) / "long.h5"
        seconds = run(args.max_n, long)
        from aiml.store.runfile import RunFile

        with RunFile.open(long) as f:
            metrics = f.metrics()
        per_n = {}
        for n in (100, 300, 600, 1200):
            if n > args.max_n:
                continue
            window = metrics["learner_s"][max(0, n - 11) : n + 10]
            per_n[str(n)] = {
                "median_s": float(np.median(window)),
                "max_s": float(np.max(window)),
                "training_points": int(np.median(metrics["n_xc"][max(0, n - 11) : n + 10]) + n),
            }
            print(f"n={n}: learner {per_n[str(n)]['median_s']:.3f} s per iteration (median of 21)")
        results["learner_per_iteration"] = {
            "settings": "thesis: 30 epochs, 30x30 integral grid, 100x100 exploration grid; planar-arm, seed 0",
            "by_n": per_n,
            "run_wall_s": seconds,
            "target_s_at_1200": 1.0,
        }
        results["breakdown_at_max_n"] = breakdown(long)
        print(json.dumps(results["breakdown_at_max_n"], indent=1))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=2, sort_keys=True))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
