"""``sim-arm``: the thesis's simulated human arm, 2 joints driven by 6 Hill-type muscles.

A 2-DoF sagittal-plane arm (shoulder anteversion, elbow flexion) with six Haeufle et al. (2014)
muscle-tendon units and Hatze activation dynamics, built from the project's arm specification
(the "spec", summarised in ``docs/sim-arm.md``; every value and its source in
``params_muscle.py`` / ``params_body.py``, imported through ``params.py``; section numbers
below refer to it). One module per job:

- :mod:`.params`: every number of the model, typed and sourced (pydantic), and the derived
  constants the right-hand side uses (:class:`~.params.ArmConstants`).
- :mod:`.muscle`: the MTU element laws and the explicit contraction dynamics (spec §2).
- :mod:`.activation`: Hatze activation written in the activation itself (spec §3).
- :mod:`.skeleton`: geometry (moment arms, MTU lengths; spec §5), the double pendulum with
  gravity and joint limits (spec §6) and the hand position (spec §1).
- :mod:`.dynamics`: the assembled 16-dim ODE ``dy/dt = f(y, u)`` and its Jacobian (spec §7).
- :mod:`.simulate`: consistent initial states, the integration with equilibrium detection and
  the picklable entry point :func:`~.simulate.simulate` used in-process and by worker pools.
- :mod:`.plant`: the :class:`~.plant.SimArm` plugin (the ``Plant`` protocol).
- :mod:`.feedback`, :mod:`.hold`: hybrid control, the lambda feedback (6.5) closed inside the ODE,
  with an optional force pulse at the hand (``SimArm.hold_with_feedback``).

The hooks for tools outside the plant: ``simulate(u, start_state, params, settings) -> SimResult``,
``rest_state(params)`` and ``hand_position(q, params)``, all in :mod:`.simulate` (import them from
there: this package does not re-export them, so ``aiml_std.plants.sim_arm.simulate`` stays the module).
"""
