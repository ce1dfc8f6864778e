"""Profile one learner iteration on a prepared state (issue 11, item 4; docs/results.md "Scale-out").

    python bench/profile_learner.py [--n 1200] [--threads 1] [--width 64]

The state: ``n - 1`` random planar-arm commands and their outcomes told to the forward model (the
thesis's settings: l = 0.5, beta = 2, 30 epochs, grids 30 x 30 and 100 x 100), two warm-up
iterations, then one profiled iteration (cProfile, by internal time) and, for scale, the GEMM of
shape ``(P, n) x (n, n)`` that the error scale's training path performs once per epoch.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import pstats
import time

import torch
from prepared_state import prepared_learner


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--n", type=int, default=1200)
    parser.add_argument("--threads", type=int, default=None)
    parser.add_argument("--width", type=int, default=None, help="the mlp inverse's width (default: its default)")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    n = args.n
    learner, plugins, resolved = prepared_learner(n, inverse={"width": args.width} if args.width else None)
    for _ in range(2):
        proposal = learner.propose()
        learner.tell(proposal.u, proposal.target, plugins.plant.apply(proposal.u))
    profile = cProfile.Profile()
    profile.enable()
    proposal = learner.propose()
    update = learner.tell(proposal.u, proposal.target, plugins.plant.apply(proposal.u))
    profile.disable()
    P = update.n + update.n_xc
    print(
        f"n={n} torch threads={torch.get_num_threads()}: propose {proposal.seconds:.3f} s, tell {update.seconds:.3f} s"
    )
    text = io.StringIO()
    pstats.Stats(profile, stream=text).sort_stats("tottime").print_stats(12)
    print(text.getvalue())
    a = torch.randn(P, update.n, dtype=torch.float64)
    b = torch.randn(update.n, update.n, dtype=torch.float64)
    a @ b
    start = time.perf_counter()
    for _ in range(5):
        a @ b
    seconds = (time.perf_counter() - start) / 5
    rate = 2 * P * update.n**2 / seconds / 1e9
    epochs = resolved.config.method.epochs
    print(f"({P}, {update.n}) x ({update.n}, {update.n}) GEMM: {seconds:.3f} s = {rate:.1f} GFLOP/s; x {epochs} epochs")
    plugins.plant.close()


if __name__ == "__main__":
    main()
