"""``sim-arm``: the thesis's simulated musculoskeletal arm as a :class:`aiml.protocols.Plant`.

A command ``u in [0, 1]^6`` (muscle stimulations, spec muscle order) is held until the arm comes to
rest (:func:`.simulate.simulate`); the outcome is the equilibrium hand position (m) or joint angles
(rad). See the package docstring for the module layout and ``docs/sim-arm.md`` for the model.
"""

from __future__ import annotations

import math
import multiprocessing
import os
from collections.abc import Mapping
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import Field

from aiml.errors import PlantError, UsageError
from aiml.protocols import PluginContext
from aiml.types import Box, FloatArray, Outcome, Trajectory
from aiml_std.plants.reachable_raster import ReachableRaster
from aiml_std.plants.sim_arm.feedback import Feedback
from aiml_std.plants.sim_arm.hold import Pulse, hold
from aiml_std.plants.sim_arm.params import ArmParams, derive
from aiml_std.plants.sim_arm.simulate import U0, SimResult, SimSettings, hand_position, rest_state, simulate_many
from aiml_std.plants.sim_arm.simulate import simulate as simulate_one

#: Tolerance of the range check of a command (``u`` may exceed ``[0, 1]`` by this much; it is then clipped).
U_TOLERANCE = 1e-12
#: Default bounding box of the hand (m): contains every equilibrium of the default arm (see :class:`SimArm`).
HAND_BOX = Box((-0.2, -0.75), (0.75, 0.35))
#: Default bounding box of the joint angles (rad): every measured equilibrium posture (shoulder -20..86 deg,
#: elbow 4..150 deg) with a margin of at least 0.15 rad, and the retroversion and flexion limits (-30 and
#: 150 deg) plus the ~5 deg their springs let the joints penetrate.
JOINT_BOX = Box((-0.65, -0.1), (1.7, 2.8))
#: The shipped raster of the true reachable set (hand outcome, default parameters).
DATA_FILE = Path(__file__).resolve().parents[2] / "data" / "sim_arm_reachable.npz"
#: grid137 of the built-in set, frozen (drawn on the first raster, 2026-12-12; the raster was rebuilt since with
#: weak commands, which added a fringe above the shoulder): every result in docs/results.md uses these 137 targets.
GRID137_FILE = DATA_FILE.with_name("sim_arm_grid137.csv")
#: Geometry of the reaching experiments (m): the thesis's out-of-center square (6.17: start pi(0.4, -0.2),
#: a 20 cm square), and 4 attractor targets (middle, top, right, bottom) with 6 start positions spread over
#: the part of the workspace the default exploration covers (thesis 6.28 gives them only as a figure).
HAND_EXPERIMENTS: dict[str, dict[str, Any]] = {
    "out-of-center": {"centre": (0.4, -0.2), "size": 0.2},
    "attractor": {
        "targets": ((0.45, -0.2), (0.45, 0.1), (0.6, -0.1), (0.45, -0.45)),
        "starts": ((0.4, -0.5), (0.55, -0.45), (0.62, -0.25), (0.55, 0.1), (0.4, 0.15), (0.38, -0.2)),
    },
}
#: Chunks per worker in :meth:`SimArm.apply_batch` (load balance vs. per-task overhead).
CHUNKS_PER_WORKER = 4


class SimArm:
    """The 2-joint, 6-muscle arm of the thesis (Haeufle 2014 MTUs, Hatze activation), held to equilibrium.

    Attributes:
        limits: ``[0, 1]^6``, the admissible stimulations.
        bounding_box: the hand box ``[-0.2, 0.75] x [-0.75, 0.35]`` m (outcome ``"hand"``) or the
            joint box ``[-0.65, 1.7] x [-0.1, 2.8]`` rad (``"joints"``).
        u0: ``(0.22, 0.05, 0.12, 0.05, 0.15, 0.12)``, the thesis's first command (6.1).
        x_units: ``"m"`` (hand) or ``"rad"`` (joints).
        antagonistic_pairs: ``((0, 1), (2, 3), (4, 5))``: shoulder, elbow and bi-articular pairs.
        rest: the fixed rest state ``(16,)``, the equilibrium under ``u0``.
        state: the current state ``(16,)``, where the next :meth:`apply` starts with ``start = "previous"``.

    About 2 % of uniform random commands miss the 6 s hold; the fixed-point test settles most of them
    (6 of 7 of 400, docs/sim-arm.md), the rest are reported ``settled=False``. The default bounding
    box is wider than the thesis's (our arm reaches further up and forward); a run may override it
    (``method.bounding_box``). The measurements behind both:
    docs/sim-arm.md, "Known deviations from the thesis's arm".
    """

    class Config(SimSettings):
        """Outcome, start state, parallelism and the model; the inherited fields set the solver and equilibrium test."""

        outcome: Literal["hand", "joints"] = Field(
            "hand", description="what x is: the hand position (m, spec §1) or the joint angles (rad)"
        )
        start: Literal["previous", "rest"] = Field(
            "rest",
            description="where apply() starts: the fixed rest state (the u0 equilibrium; default, like the robot "
            "protocol of thesis 6.12, so an outcome is a function of the command, the attractor assumption 3.10) "
            "or the previous equilibrium of this plant (as a free-moving arm: a few commands then have two "
            "equilibria, docs/sim-arm.md); apply_batch always starts from rest",
        )
        workers: int | None = Field(
            None, ge=1, le=256, description="processes for apply_batch (count); default os.cpu_count(); 1 = in-process"
        )
        pool_start: Literal["fork", "forkserver", "spawn"] = Field(
            "fork",
            description="how apply_batch starts its workers (multiprocessing start method): 'fork' starts at once and "
            "works from any script; 'forkserver'/'spawn' avoid forking a multi-threaded parent but re-import the "
            "main module (scripts need an if __name__ == '__main__' guard); falls back to 'spawn' where unavailable",
        )
        params: ArmParams = Field(default_factory=ArmParams, description="the model's parameters (docs/sim-arm.md)")
        reachable_file: str | None = Field(
            "builtin",
            description="occupancy raster (.npz) of the true reachable set, for true_reachable, "
            "distance_to_reachable and the grid137 targets; 'builtin' = the file shipped with the plugin "
            "(made for the default parameters and the hand outcome; regenerate with "
            "`python -m aiml_std.plants.sim_arm.reachable_set`); null = none",
        )

    def __init__(self, config: SimArm.Config, ctx: PluginContext) -> None:
        """Build the arm and compute its rest state (about 0.1 s; cached per parameter set)."""
        self.config = config
        self.ctx = ctx  # the simulation is deterministic: ctx.rng is not used
        self.params = config.params
        self.settings = SimSettings(**{k: getattr(config, k) for k in SimSettings.model_fields})
        self.limits = Box.unit(6)
        self.u0: FloatArray = np.array(U0, dtype=np.float64)
        self.antagonistic_pairs: tuple[tuple[int, int], ...] = ((0, 1), (2, 3), (4, 5))
        self.x_units = "m" if config.outcome == "hand" else "rad"
        self.bounding_box = HAND_BOX if config.outcome == "hand" else JOINT_BOX
        self.experiment_defaults = HAND_EXPERIMENTS if config.outcome == "hand" else {}
        self.workers = config.workers or os.cpu_count() or 1
        try:
            self.rest = rest_state(self.params)
        except RuntimeError as exc:
            raise PlantError(str(exc)) from exc
        self.state = self.rest.copy()
        self._pool: ProcessPoolExecutor | None = None
        self._raster: ReachableRaster | None = None
        self._targets: FloatArray | None = None

    # ------------------------------------------------------------------ commands

    def _check_commands(self, u: Any, batch: bool) -> FloatArray:
        arr = np.asarray(u, dtype=np.float64)
        want = "(N, 6)" if batch else "(6,)"
        if arr.ndim != (2 if batch else 1) or arr.shape[-1] != 6:
            raise UsageError(f"sim-arm: commands must have shape {want}, got {np.shape(u)}")
        if not np.all(np.isfinite(arr)):
            raise UsageError("sim-arm: commands must be finite stimulations in [0, 1]^6; got NaN or inf")
        if arr.size and (arr.min() < -U_TOLERANCE or arr.max() > 1.0 + U_TOLERANCE):
            raise UsageError(
                f"sim-arm: stimulations must lie in [0, 1]^6; got values in [{arr.min():.6g}, {arr.max():.6g}]"
            )
        return np.clip(arr, 0.0, 1.0)

    def _outcome(self, res: SimResult) -> Outcome:
        if not np.all(np.isfinite(res.y)):
            raise PlantError(f"sim-arm: the simulation diverged ({res.message or 'non-finite state'})")
        q = res.y[0:2].copy()
        hand = hand_position(q, self.params)
        extras: dict[str, Any] = {
            "q": q,
            "l_ce": res.l_ce.copy(),
            "a": res.a.copy(),
            "hand": hand,
            "fixed_point": np.bool_(res.fixed_point),  # settled by the fixed-point test at max_time
        }
        if res.message:
            extras["message"] = res.message
        if res.times is not None:
            extras["trajectory_t"], extras["trajectory_y"] = res.times, res.states
        x = hand if self.config.outcome == "hand" else q
        return Outcome(x=x.copy(), settled=bool(res.settled), time_s=float(res.t), extras=extras)

    def apply(self, u: FloatArray) -> Outcome:
        """Hold ``u`` ``(6,)`` in ``[0, 1]^6`` until equilibrium; ``UsageError`` for any other input.

        Starts from :attr:`state` (``start = "previous"``, then updated to where the arm ends) or the
        rest state. ``time_s`` is the simulated time until equilibrium was detected (or ``max_time``).
        """
        checked = self._check_commands(u, batch=False)
        start = self.state if self.config.start == "previous" else self.rest
        res = simulate_one(checked, start, self.params, self.settings)
        out = self._outcome(res)
        self.state = res.y.copy()
        return out

    def apply_batch(self, commands: FloatArray) -> list[Outcome]:
        """One :class:`Outcome` per row of ``commands`` ``(N, 6)``, each from the rest state, on ``workers`` processes.

        Results do not depend on the order, the batching or the number of workers (bit-identical):
        every command is integrated on its own from the same start. :attr:`state` is not changed.
        """
        checked = self._check_commands(commands, batch=True)
        n = len(checked)
        if n == 0:
            return []
        if self.workers == 1 or n == 1:
            results = simulate_many(checked, self.rest, self.params, self.settings)
        else:
            size = max(1, math.ceil(n / (self.workers * CHUNKS_PER_WORKER)))
            chunks = [checked[i : i + size] for i in range(0, n, size)]
            pool = self._get_pool()
            futures = [pool.submit(simulate_many, c, self.rest, self.params, self.settings) for c in chunks]
            results = [r for f in futures for r in f.result()]
        return [self._outcome(r) for r in results]

    def trajectory(self, u: FloatArray, start: FloatArray) -> Trajectory:
        """Settle under ``start`` (from the rest state), then hold ``u``: the motion to the new equilibrium.

        ``x`` along the way is the hand position (m) or the joint angles (rad), as the outcome; every
        solver step is kept (the steps are not uniform in time). :attr:`state` is not changed.
        """
        first = self._check_commands(start, batch=False)
        command = self._check_commands(u, batch=False)
        begin = simulate_one(first, self.rest, self.params, self.settings)
        recorded = self.settings.model_copy(update={"record_trajectory": True})
        res = simulate_one(command, begin.y, self.params, recorded)
        out = self._outcome(res)
        q = res.states[:, 0:2]
        x = hand_position(q, self.params) if self.config.outcome == "hand" else q
        return Trajectory(t=np.asarray(res.times, dtype=np.float64), x=np.asarray(x, dtype=np.float64), outcome=out)

    def stiffness(self, u: FloatArray) -> FloatArray:
        """Joint stiffness ``K`` ``(2, 2)`` (N m/rad) at the equilibrium of ``u`` (``MeasuresStiffness``).

        Measured with a small torque perturbation at the equilibrium reached from the rest state
        (:mod:`.stiffness`); :attr:`state` is not changed. ``PlantError`` if ``u`` does not settle.
        """
        from aiml_std.plants.sim_arm.stiffness import perturbed_stiffness

        checked = self._check_commands(u, batch=False)
        res = simulate_one(checked, self.rest, self.params, self.settings)
        if not res.settled or not np.all(np.isfinite(res.y)):
            raise PlantError("sim-arm: the command did not settle, so it has no equilibrium stiffness")
        return perturbed_stiffness(derive(self.params), res.y, checked)

    # ------------------------------------------------------------------ hybrid control (SimulatesFeedback)

    #: The extra in which :meth:`apply` reports the lengths the feedback acts on (contractile elements, m).
    lengths_extra = "l_ce"

    def hold_with_feedback(
        self,
        u: FloatArray,
        lam: FloatArray | None,
        kp: float | FloatArray,
        kd: float | FloatArray,
        start: FloatArray | None = None,
        force: FloatArray | None = None,
        pulse_start: float = 0.0,
        pulse_duration: float = 0.0,
    ) -> Trajectory:
        """Hold ``u`` under ``u + K_p L_opt^-1 (l_CE - lam) - K_d dl_CE/dt`` (6.5), clipped to ``[0, 1]``.

        ``lam`` ``(6,)`` (m) are the target CE lengths (``None``: open loop), ``kp`` (-) and ``kd`` (s/m)
        the gains (scalars or ``(6,)``), ``force`` ``(2,)`` a force (N) at the hand from ``pulse_start``
        for ``pulse_duration`` s (:class:`aiml.protocols.SimulatesFeedback`). ``start`` is settled from the
        rest state without feedback; ``None`` settles this closed loop from the open-loop equilibrium of
        ``u`` first. The motion is sampled every 5 ms (:mod:`.hold`); :attr:`state` is not changed.
        """
        command = self._check_commands(u, batch=False)
        law = Feedback.of(
            derive(self.params),
            command,
            None if lam is None else self._finite(lam, "lam", 6),
            self._gain(kp, "kp"),
            self._gain(kd, "kd"),
        )
        pulse = None
        if force is not None:
            if not (
                np.isfinite(pulse_start) and pulse_start >= 0 and np.isfinite(pulse_duration) and pulse_duration >= 0
            ):
                raise UsageError(
                    f"sim-arm: pulse start and duration must be >= 0 s, got {pulse_start}, {pulse_duration}"
                )
            pulse = Pulse(self._finite(force, "force", 2), float(pulse_start), float(pulse_duration))
        if start is None:
            settled = simulate_one(command, self.rest, self.params, self.settings)
            y0 = hold(law, settled.y, self.params, self.settings).y
        else:
            y0 = simulate_one(self._check_commands(start, batch=False), self.rest, self.params, self.settings).y
        res = hold(law, y0, self.params, self.settings, pulse)
        sim = SimResult(
            y=res.y,
            y_integrated=res.states[-1],
            t=res.time,
            settled=res.settled,
            polished=res.polished,
            n_steps=res.n_steps,
            message=res.message,
        )
        out = self._outcome(sim)
        out.extras["trajectory_u"] = res.u
        q = res.states[:, 0:2]
        x = hand_position(q, self.params) if self.config.outcome == "hand" else q
        return Trajectory(t=res.t, x=np.asarray(x, dtype=np.float64), outcome=out)

    @staticmethod
    def _finite(value: Any, name: str, size: int) -> FloatArray:
        arr = np.asarray(value, dtype=np.float64)
        if arr.shape != (size,) or not np.all(np.isfinite(arr)):
            raise UsageError(f"sim-arm: {name} must be {size} finite numbers, got shape {arr.shape}")
        return arr

    @staticmethod
    def _gain(value: Any, name: str) -> FloatArray:
        arr = np.broadcast_to(np.asarray(value, dtype=np.float64), (6,)) if np.ndim(value) == 0 else np.asarray(value)
        if arr.shape != (6,) or not np.all(np.isfinite(arr)):
            raise UsageError(f"sim-arm: gain {name} must be a finite number or 6 of them, got {value!r}")
        return np.asarray(arr, dtype=np.float64)

    def _get_pool(self) -> ProcessPoolExecutor:
        if self._pool is None:
            # the workers run only NumPy/SciPy code of this plugin (no torch, no OpenMP): fork is safe for them
            method = self.config.pool_start
            if method not in multiprocessing.get_all_start_methods():
                method = "spawn"
            ctx = multiprocessing.get_context(method)
            if method == "forkserver":
                ctx.set_forkserver_preload(["aiml_std.plants.sim_arm.simulate"])
            self._pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=ctx)
        return self._pool

    def close(self) -> None:
        """Shut the worker pool down (if one was started); safe to call twice."""
        pool, self._pool = self._pool, None
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)

    # ------------------------------------------------------------------ the true reachable set

    target_names: tuple[str, ...] = ("grid137",)

    def _reachable(self) -> ReachableRaster:
        """The raster of the true reachable set (loaded once), or a clear error why there is none."""
        if self._raster is not None:
            return self._raster
        source = self.config.reachable_file
        how = (
            "regenerate it with `python -m aiml_std.plants.sim_arm.reachable_set --out FILE` "
            "and set plant.reachable_file"
        )
        if source is None:
            raise UsageError(f"sim-arm: plant.reachable_file is null, so the true reachable set is unknown; {how}")
        if source == "builtin":
            if self.config.outcome != "hand" or self.params != ArmParams():
                raise UsageError(
                    f"sim-arm: the built-in reachable set is for the default parameters and the hand outcome; {how}"
                )
            path = DATA_FILE
        else:
            path = Path(source)
        if not path.is_file():
            raise UsageError(f"sim-arm: reachable-set file {str(path)!r} does not exist; {how}")
        self._raster = ReachableRaster.load(path)
        return self._raster

    def true_reachable(self, x: FloatArray) -> np.ndarray:
        """Mask ``(N,)`` of the rows of ``x`` ``(N, 2)`` in the sampled reachable set (cell size ~4 mm)."""
        return self._reachable().contains(x)

    def distance_to_reachable(self, x: FloatArray) -> FloatArray:
        """Distance ``(N,)`` (m) from each row of ``x`` to the sampled reachable set, 0 inside (± one cell)."""
        return self._reachable().distance(x)

    def targets(self, name: str) -> FloatArray:
        """``grid137``: 137 points of a regular lattice inside the reachable set, 1 cm from its edge (6.4).

        For the built-in set the frozen list :data:`GRID137_FILE` (drawn the same way on the first raster, all
        inside the current one); for a ``reachable_file`` of your own, drawn on it."""
        if name not in self.target_names:
            raise KeyError(name)
        if self._targets is None:
            raster = self._reachable()
            if self.config.reachable_file == "builtin":
                self._targets = np.loadtxt(GRID137_FILE, delimiter=",", comments="#").reshape(-1, 2)
            else:
                self._targets = raster.grid_targets(137, margin=0.01)
        return self._targets.copy()

    def state_dict(self) -> dict[str, FloatArray]:
        """The arm's state, where the next ``start = "previous"`` experiment begins (:class:`HasState`)."""
        return {"state": self.state.copy()}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        if "state" in state:
            restored = np.asarray(state["state"], dtype=np.float64)
            if restored.shape != self.rest.shape:
                raise ValueError(f"sim-arm: a stored state of shape {restored.shape}, expected {self.rest.shape}")
            self.state = restored.copy()

    def reset(self) -> None:
        """Put the arm back to the rest state (the next ``start = "previous"`` apply starts there)."""
        self.state = self.rest.copy()

    # ------------------------------------------------------------------ method defaults

    @classmethod
    def method_defaults(cls, config: SimArm.Config | Mapping[str, Any] | None = None) -> dict[str, Any]:
        """The thesis's geometry and bootstrap (6.1); kernel and ``beta`` are learned from the data.

        Hand (m): c 0.02, d_X 0.1, d_T 0.02, n_T 200, 22 noisy starts with sigma 1/15 and 1/30,
        eta 1e-5, 30 epochs, lr 5e-4. Joints (rad): every setting in x units is multiplied by
        3 rad/m (about 1 / L1: the hand moves ~0.33 m per radian of shoulder rotation), so the
        method sees the same geometry in other units: c 0.06, d_X 0.3, d_T 0.06.

        Not set here, so the method's automatic path chooses them: the kernel length-scales, sigma
        and mean prior (krr ``'auto'``: marginal likelihood), and ``beta`` (``method.beta = 'auto'``:
        leave-one-out calibration). The thesis's hand-tuned values (l = 0.2, sigma = 1e-3, beta = 2,
        mean prior (0.4, -0.3) m) are in ``examples/sim-arm-thesis.toml``; on this arm they let the
        bound fail at about half the targets (docs/results.md).
        """
        if config is None:
            cfg = cls.Config()
        elif isinstance(config, cls.Config):
            cfg = config
        else:
            cfg = cls.Config.model_validate(dict(config))
        common = {
            "target_memory": 200,
            "n_noisy": 22,
            "noise_common": 1 / 15,
            "noise_opposite": 1 / 30,
            "eta": 1e-5,
            "epochs": 30,
        }
        if cfg.outcome == "hand":
            method = {"c": 0.02, "trust_radius": 0.1, "target_separation": 0.02, **common}
        else:
            method = {"c": 0.06, "trust_radius": 0.3, "target_separation": 0.06, **common}
        return {"method": method, "inverse": {"lr": 5e-4}}
