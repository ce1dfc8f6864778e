"""Joint stiffness measured by a small torque perturbation (``MeasuresStiffness``, thesis 3.4, 5.6.1).

Definition: hold the command ``u`` until equilibrium ``q`` (from the rest state, as
:meth:`SimArm.apply_batch`), then add an external joint torque ``+-h e_j`` (N m) and solve the static
equilibrium again with the same stimulations, the muscles' contractile elements re-equilibrated and
the arm at rest (:func:`.statics.solve_static`: force-length relations, no velocity term, gravity and
the joint-limit springs included). With ``dq_j`` the posture change of ``+h e_j`` minus that of ``-h e_j``,
``Q = [dq_1, dq_2] / (2h)`` is the compliance, and the joint stiffness is

    K = Q^-1   (2 x 2, N m / rad),   K = -d tau_net / d q at the equilibrium.

So the number is the response a small push would see, not a formula: it agrees with the Schur
complement of the torque balance (:func:`.statics.joint_stiffness`) to the finite-difference error.
"""

from __future__ import annotations

import numpy as np

from aiml.errors import PlantError
from aiml_std.plants.sim_arm.params import ArmConstants
from aiml_std.plants.sim_arm.statics import solve_static

#: Size of the torque perturbation (N m): small against gravity's few N m, large against the solver's tolerance.
TORQUE_STEP = 0.02


def perturbed_stiffness(C: ArmConstants, y: np.ndarray, u: np.ndarray, step: float = TORQUE_STEP) -> np.ndarray:
    """``K`` ``(2, 2)`` (N m/rad) at the equilibrium state ``y`` ``(16,)`` of ``u`` ``(6,)`` by central torque steps."""
    x0 = np.concatenate((y[0:2], y[4:10]))
    compliance = np.empty((2, 2))
    for j in range(2):
        ends = []
        for sign in (1.0, -1.0):
            torque = np.zeros(2)
            torque[j] = sign * step
            x = solve_static(C, x0, u, torque=torque, radius=0.5)
            if x is None:
                raise PlantError(f"sim-arm: no static equilibrium under a {sign * step:+g} N m torque on joint {j}")
            ends.append(x[0:2])
        compliance[:, j] = (ends[0] - ends[1]) / (2.0 * step)
    stiffness: np.ndarray = np.linalg.inv(compliance)
    return stiffness
