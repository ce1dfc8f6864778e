"""Figure of ``aiml experiment cocontraction``: stiffness and reaching error against the co-contraction p."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from aiml.types import error_scale


def stiffness_vs_p(arrays: dict[str, np.ndarray], units: str, path: Path) -> Path:
    """Left: ``trace K`` (N m/rad) against ``p``, one line per posture; right: the reaching error at each ``p``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from aiml.analysis.report.figures import DPI

    scale, unit = error_scale(units)
    p, postures = arrays["levels"], arrays["postures"]
    fig, (left, right) = plt.subplots(1, 2, figsize=(10.0, 4.2))
    for j, x in enumerate(postures):
        label = "x = (" + ", ".join(f"{v * scale:.0f}" for v in x) + f") {unit}"
        left.plot(p, arrays["stiffness_trace"][j], "o-", color=f"C{j}", label=label)
        right.plot(p, arrays["error"][j] * scale, "o-", color=f"C{j}", label=label)
    left.set_xlabel("co-contraction ground level p (U units)")
    left.set_ylabel("joint stiffness trace K (N m / rad)")
    left.set_title("measured stiffness at the equilibrium of pi(x, p) + p")
    right.set_xlabel("co-contraction ground level p (U units)")
    right.set_ylabel(f"reaching error ({unit})")
    right.set_title("reaching error at each p")
    left.legend(fontsize=7)
    for ax in (left, right):
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path
