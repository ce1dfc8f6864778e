"""``expansion``: the thesis's fill-distance explorer, interleaved with expansion steps in command space.

Why (measured on sim-arm, docs/results.md): the thesis's argmax of the fill-distance lower
bound (5.83) only ever picks targets whose error estimate is already small, i.e. near
commands that were tried. A part of the reachable set that needs commands a length-scale or
more from every tried one is never chosen: inside the trust region its bound is negative while
gaps inside ``X_c`` offer a positive one, and ``pi`` extrapolates away from it. Whether a run
finds such a region was decided by chance in the first hundred points.

An expansion step therefore chooses a *command*, not a target (:class:`CommandProposal`):

1. candidates: the inverse's commands ``pi(x_i)`` for the reached configurations, moved by
   random steps of several sizes (a share of each input's width drawn log-uniformly) and
   clipped to the limits (so faces of ``U``, e.g. a muscle switched off, are candidates too).
   Starting from ``pi(D_X)`` rather than from arbitrary commands keeps the new data next to the
   manifold of commands the inverse uses, so the inverse can extend it (commands far from it
   drew the inverse into saturated corners of ``U`` in our sim-arm trials);
2. a trust region in ``U``: only candidates whose error scale ``s(u)`` (Def. 5.17, in [0, 1]
   for a unit kernel) stays below ``uncertainty_limit`` count: the forward model's
   prediction there is still informed by data, and each step moves at most about half a
   length-scale beyond the tried commands, whatever the plant's length-scales are. With
   ``adapt_trust_region`` the limit follows the ratio of the gain each expansion step made to the
   gain it was predicted to make, as a trust-region radius does (Nocedal & Wright 2006, *Numerical
   Optimization*, Algorithm 4.1): halved when the ratio falls under 1/4, doubled (up to
   ``uncertainty_limit``) when it exceeds 3/4. Why (measured on sim-arm, docs/learned-settings.md): the
   candidate farthest from the data by its prediction is, at the fixed limit 0.5, mostly an
   extrapolation artefact (median predicted gains of 79-510 mm after 150 points, real ones of 4-17 mm),
   while the best candidates with ``s <= 0.05`` made 85-95 % of their predicted gain; which level is
   trustworthy depends on the plant and on ``n``, so the run measures it (on planar-arm the limit never
   leaves ``uncertainty_limit``);
3. optionally (``unsettled_radius > 0``; off by default, see docs/results.md: on sim-arm it
   stopped the waste but did not improve coverage over 5 seeds) away from commands that did
   not settle: a candidate closer than ``unsettled_radius``
   length-scales (in the forward model's kernel coordinates, :class:`HasKernelCoordinates`)
   to a command whose outcome did not settle is dropped. Such commands never enter the data,
   so without this the same unsettled corner of ``U`` (on sim-arm: every muscle nearly off,
   an arm that swings for longer than the plant waits) is proposed again and again;
4. optionally (``box_only``; off by default, see docs/results.md) only candidates whose predicted
   outcome lies in the plant's bounding box;
5. the choice: the candidate whose predicted outcome ``phi(u)`` lies farthest from the reached
   configurations ``D_X`` (the predicted gain in fill distance).

Optionally (``command_bound_steps``; off by default) every (5.83) step competes with the best candidate
command by the lower bound (5.53) of a command, ``dist(phi(u), D_X) - ||beta s(u) + f||``: the one with
the larger proven gain in fill distance is applied. Where the forward map is flat (a joint limit),
``pi`` cannot be trained towards the targets beside it (the gradient through the model vanishes) and
(5.83)'s best proven gain stays near zero for hundreds of rows (docs/results.md); a command step does
not need ``pi`` to get there first. Such steps are not scored for the share.

How often: a share ``p`` of the proposals are expansions (the rest are (5.83)); ``p`` follows
the recent expansions' success, i.e. whether their outcomes landed at least ``max(d_T, c)``
from every earlier outcome (scored when the next batch begins, so several expansion steps may share
a batch, ``run.batch``): while expansion keeps finding new configurations ``p`` stays at
``share_max``, once it only lands among known ones ``p`` falls towards ``share_min``. With
``share_stalled > 0`` (off by default) the (5.83) steps are scored the same way, and while they
succeed less often than the expansion steps ``p`` rises to match the two rates (at most
``share_stalled``). The schedule is a deterministic accumulator (no extra randomness), and the explorer's state
(the success record) is part of the checkpoint, so runs are reproducible and resumable.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Literal

import numpy as np
import torch
from pydantic import BaseModel, ConfigDict, Field

from aiml.method.estimate import ErrorBound, as_tensor, min_distance
from aiml.protocols import CommandProposal, ExplorationContext, HasKernelCoordinates, PluginContext, StateDict
from aiml_std.explorers.fill_distance import trust_region_target


class Expansion:
    """(5.83) interleaved with command-space expansion steps whose share adapts to their success."""

    class Config(BaseModel):
        model_config = ConfigDict(extra="forbid")

        share_max: float = Field(0.25, ge=0.0, le=1.0, description="share of expansion steps while they succeed (-)")
        share_min: float = Field(0.05, ge=0.0, le=1.0, description="share of expansion steps once they stop (-)")
        share_stalled: float = Field(
            0.0,
            ge=0.0,
            le=1.0,
            description="largest share of expansion steps while the (5.83) steps add new configurations less often "
            "than the expansion steps (-); the share then matches the two success rates; 0 = off (default: on "
            "sim-arm it reshuffled which seeds did well, docs/results.md)",
        )
        window: int = Field(10, ge=1, le=1000, description="recent expansion steps that set the share (count)")
        candidates: int = Field(4096, ge=16, le=1_000_000, description="candidate commands per expansion step (count)")
        uncertainty_limit: float = Field(
            0.5,
            gt=0.0,
            lt=1.0,
            description="trust region in U: largest error scale s(u) (-) of a candidate (0 = at the data, 1 = no data)",
        )
        adapt_trust_region: bool = Field(
            False,
            description="adapt the trust region in U to the expansion steps' gain ratio (made / predicted gain in "
            "fill distance): halved under 1/4, doubled above 3/4, between uncertainty_floor and uncertainty_limit "
            "(Nocedal & Wright 2006, Alg. 4.1)",
        )
        uncertainty_floor: float = Field(
            0.01,
            gt=0.0,
            lt=1.0,
            description="smallest trust region in U that the adaptation may reach, as an error scale s(u) (-)",
        )
        unsettled_radius: float = Field(
            0.0,
            ge=0.0,
            le=100.0,
            description="smallest distance of a candidate from a command that did not settle, in kernel "
            "length-scales (-); 0 disables",
        )
        box_only: bool = Field(
            False,
            description="drop candidates whose predicted outcome lies outside the bounding box (the box holds "
            "every reachable outcome: such a prediction is an extrapolation artefact); all are kept if none is "
            "inside; off by default (on sim-arm it reshuffled which seeds did well, docs/results.md)",
        )
        step_from: Literal["inverse", "inverse+data"] = Field(
            "inverse",
            description="where the random steps start: 'inverse' = the inverse's commands pi(x_i) for the reached "
            "configurations; 'inverse+data' = those and the data commands u_i themselves (a command that reached "
            "a new configuration the inverse does not reproduce can be followed up)",
        )
        gain: Literal["predicted", "lower-bound"] = Field(
            "predicted",
            description="how a candidate is ranked: 'predicted' = distance of its predicted outcome from the data; "
            "'lower-bound' = that distance minus its error bound ||beta s(u) + f|| (the fill-distance lower "
            "bound (5.53) of a command: the gain surely made)",
        )
        command_bound_steps: bool = Field(
            False,
            description="before each (5.83) step, rank the expansion candidates by the lower bound (5.53) of a "
            "command, dist(phi(u), D_X) - ||beta s(u) + f||, and apply the best one instead of pi(x*) when its "
            "bound beats the (5.83) target's own (5.53), dist(x*, D_X) - eps(x*): the step with the larger proven "
            "gain in fill distance (pi stalls where the forward map is flat, e.g. at a joint limit); off by default",
        )
        follow_up: int = Field(
            0,
            ge=0,
            le=10,
            description="target steps at the outcome of each successful expansion step (count; 0 = off): "
            "pi(x_new) is applied there, so the new region also gets data on the inverse's own commands, which "
            "the inverse can extend (an expansion command may lie on another branch of the redundant map)",
        )
        consolidate: float = Field(
            0.0,
            ge=0.0,
            le=1.0,
            description="share of the proposals that are consolidation targets (-; 0 = off): the data outcome "
            "whose error estimate is the smallest of those >= c (a configuration the plant reached that X_c "
            "does not hold yet), so the inverse's own command there is measured",
        )
        consolidate_when: Literal["always", "expansion-stalls"] = Field(
            "always",
            description="when the consolidation targets come: 'always' = the share `consolidate` from the first "
            "row; 'expansion-stalls' = `consolidate` x (1 - r_e), r_e the recent expansion steps' success rate "
            "(the steps that set `share`): none while expansion still finds new configurations, the full share "
            "once it only lands among known ones (the inverse, not the data, then limits X_c)",
        )
        face_share: float = Field(
            0.0,
            ge=0.0,
            le=1.0,
            description="share of the expansion steps that are face steps (-; 0 = off): a command with one or two "
            "inputs of pi(x_i) set to a limit, the one farthest (in the forward model's kernel coordinates) from "
            "every tried command; no trust region: it measures a face of U the data have not reached",
        )
        step_range: tuple[float, float] = Field(
            (0.01, 0.5),
            description="range of the random steps from tried commands, as fractions of each input's width (-)",
        )

    def __init__(self, config: Config, ctx: PluginContext) -> None:
        self.config = config
        self._accumulator = 0.0
        self._outcomes: list[bool] = []  # success of each finished expansion step, oldest first
        # expansion steps not scored yet: the data count when each was proposed, and its command
        # (a NaN row: a checkpoint of an older version, scored by the row at that data index)
        self._pending_n: list[int] = []
        self._pending_u: list[np.ndarray] = []
        # the (5.83) steps: success of each finished one, and the ones of the current batch (count, data count then)
        self._target_outcomes: list[bool] = []
        self._pending_targets, self._pending_target_start = 0, 0
        self._follow_ups: list[np.ndarray] = []  # targets still to propose at new outcomes (``follow_up``)
        self._consolidate_accumulator = 0.0
        self._pending_gain: list[float] = []  # the predicted gain (m) of each pending expansion step
        self._trust_limit = config.uncertainty_limit  # the trust region in U now (``adapt_trust_region``)
        self._face_accumulator = 0.0  # face steps due among the expansion steps (``face_share``)

    # ------------------------------------------------------------------ schedule
    def share(self) -> float:
        """Current share of expansion steps.

        ``share_min + (share_max - share_min) r_e`` with ``r_e`` the recent expansion steps' success
        rate; and while the recent (5.83) steps succeed less often (``r_t < r_e``), at least
        ``r_e / (r_e + r_t)`` (probability matching between the two kinds of step), at most
        ``share_stalled``. Without a record a rate counts as 1.
        """
        cfg = self.config
        rate_expansion = self._rate(self._outcomes)
        share = cfg.share_min + (cfg.share_max - cfg.share_min) * rate_expansion
        rate_target = self._rate(self._target_outcomes)
        if rate_target < rate_expansion:
            share = max(share, min(cfg.share_stalled, rate_expansion / (rate_expansion + rate_target)))
        return share

    def consolidation_share(self) -> float:
        """Share of the non-expansion proposals that are consolidation targets (``consolidate``).

        With ``consolidate_when = "expansion-stalls"`` it is ``consolidate (1 - r_e)``: measured on
        sim-arm (docs/results.md), consolidation raised X_c once the expansion steps had stalled (switched
        on at 300 points, 7 of 8 seeds) but lowered it from the first row (4 of 7 seeds), where its steps
        took the place of steps that extend the data. The expansion steps' own success says which phase a
        run is in, on any plant: without a record (``r_e`` = 1) there is none.
        """
        cfg = self.config
        if cfg.consolidate_when == "always":
            return cfg.consolidate
        return cfg.consolidate * (1.0 - self._rate(self._outcomes))

    def _rate(self, outcomes: list[bool]) -> float:
        recent = outcomes[-self.config.window :]
        return 1.0 if not recent else float(np.mean(recent))

    def _record_pending(self, ctx: ExplorationContext) -> None:
        """Score the expansion steps of the previous batch, now that their outcomes are (or are not) in the data.

        A step succeeded if its command joined the data (it settled) at least ``max(d_T, c)`` from every
        earlier configuration. Within a batch (``ctx.pending_x`` not empty) nothing is scored yet.
        """
        if not (self._pending_n or self._pending_targets) or (ctx.pending_x is not None and len(ctx.pending_x) > 0):
            return
        data_u, data_x = np.asarray(ctx.data_u), np.asarray(ctx.data_x)
        threshold = max(ctx.target_separation, ctx.c)
        expansion_rows = []
        gains = self._pending_gain
        if len(gains) != len(self._pending_n):  # steps of an older checkpoint: no predicted gain
            gains = [np.nan] * len(self._pending_n)
        for start, u, predicted in zip(self._pending_n, self._pending_u, gains, strict=True):
            index = self._data_index(data_u, start, u)
            expansion_rows.append(index)
            self._outcomes.append(self._novel(data_x, index, threshold))
            self._adapt_trust_limit(data_x, index, predicted)
            if self._outcomes[-1] and index is not None:
                self._follow_ups += [data_x[index].copy() for _ in range(self.config.follow_up)]
        if self._pending_targets:  # (5.83) steps: the batch's other new data rows, in order; unsettled ones failed
            start = self._pending_target_start
            rows = [i for i in range(start, len(data_x)) if i not in expansion_rows][: self._pending_targets]
            self._target_outcomes += [self._novel(data_x, i, threshold) for i in rows]
            self._target_outcomes += [False] * (self._pending_targets - len(rows))
        self._pending_n, self._pending_u, self._pending_gain = [], [], []
        self._pending_targets, self._pending_target_start = 0, 0

    def _adapt_trust_limit(self, data_x: np.ndarray, index: int | None, predicted: float) -> None:
        """Trust-region update from one expansion step: ``rho`` = gain made / gain predicted (fill distance).

        The gain made is the distance of the step's outcome from every earlier one (0 if it did not settle
        or has no earlier row); a step of an older checkpoint (no predicted gain) changes nothing.
        """
        cfg = self.config
        if not cfg.adapt_trust_region or not np.isfinite(predicted):
            return
        made = 0.0
        if index is not None and index > 0:
            made = float(min_distance(data_x[index][None], data_x[:index])[0])
        rho = made / max(predicted, 1e-12)
        if rho < 0.25:
            self._trust_limit = max(cfg.uncertainty_floor, 0.5 * self._trust_limit)
        elif rho > 0.75:
            self._trust_limit = min(cfg.uncertainty_limit, 2.0 * self._trust_limit)

    @property
    def trust_limit(self) -> float:
        """The trust region in U now: the largest error scale ``s(u)`` a candidate command may have (-)."""
        return self._trust_limit

    @staticmethod
    def _novel(data_x: np.ndarray, index: int | None, threshold: float) -> bool:
        """Whether data row ``index`` (``None``: did not settle) lies ``threshold`` or more from every earlier one."""
        if index is None or index <= 0:
            return False
        return bool(float(min_distance(data_x[index][None], data_x[:index])[0]) >= threshold)

    @staticmethod
    def _data_index(data_u: np.ndarray, start: int, u: np.ndarray) -> int | None:
        """Index of command ``u`` among the data rows from ``start`` on (``None``: it did not settle)."""
        if np.all(np.isnan(u)):  # an older checkpoint: the step's row was the one at index ``start``
            return start if len(data_u) > start else None
        hits = np.flatnonzero(np.all(data_u[start:] == u, axis=1)) if len(data_u) > start else []
        return start + int(hits[0]) if len(hits) else None

    def propose(self, ctx: ExplorationContext) -> np.ndarray | CommandProposal:
        self._record_pending(ctx)
        self._accumulator += self.share()
        if self._accumulator >= 1.0 and len(ctx.data_x) > 0:
            step = self._face_or_expansion_step(ctx)
            if step is not None:
                proposal = step[0]
                self._accumulator -= 1.0
                self._pending_n.append(len(ctx.data_x))
                self._pending_u.append(np.asarray(proposal.u, dtype=np.float64).copy())
                self._pending_gain.append(step[2])
                return proposal
        self._accumulator = min(self._accumulator, 1.0)
        if self._follow_ups:  # a new outcome of an expansion step: apply the inverse there
            return self._follow_ups.pop(0)
        if self.config.consolidate > 0 and len(ctx.data_x):
            self._consolidate_accumulator += self.consolidation_share()
            if self._consolidate_accumulator >= 1.0:
                self._consolidate_accumulator -= 1.0
                target = self._consolidation_target(ctx)
                if target is not None:
                    return target
        target = trust_region_target(ctx)
        if self.config.command_bound_steps and len(ctx.data_x) > 0 and not ctx.n_parameters:
            step = self._expansion_step(ctx, gain="lower-bound")
            if step is not None and step[1] > self._target_lower_bound(ctx, target):
                return step[0]  # not scored as an expansion step: the share follows the share-driven ones
        if self.config.share_stalled > 0:  # only the stalled rule reads the (5.83) steps' record
            if self._pending_targets == 0:
                self._pending_target_start = len(ctx.data_x)
            self._pending_targets += 1
        return target

    @staticmethod
    def _consolidation_target(ctx: ExplorationContext) -> np.ndarray | None:
        """The data outcome outside ``X~_c`` (estimate >= c) with the smallest estimate, away from the recent
        targets; ``None`` if every data outcome is inside ``X~_c``."""
        data = np.asarray(ctx.data_x)
        eps = np.asarray(ctx.estimate(data).eps)
        eligible = (eps >= ctx.c) & ctx.history_allows(data)
        if not eligible.any():
            return None
        return data[int(np.argmin(np.where(eligible, eps, np.inf)))].copy()

    @staticmethod
    def _target_lower_bound(ctx: ExplorationContext, target: np.ndarray) -> float:
        """(5.53) at the (5.83) target: ``dist(x*, D_X) - eps(x*)``, the gain ``pi(x*)`` surely makes."""
        estimate = ctx.estimate(target[None])
        return float(min_distance(target[None], ctx.filled_points())[0] - estimate.eps[0])

    # ------------------------------------------------------------------ expansion step
    def _candidates(self, ctx: ExplorationContext, base: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Random steps of log-uniform size (shares of each input's width) from the rows of ``base``,
        and the index of each candidate's start row."""
        cfg = self.config
        low, high = ctx.limits.low_array, ctx.limits.high_array
        width = high - low
        rng = ctx.rng
        k, m = cfg.candidates, base.shape[1]
        origin = rng.integers(0, len(base), k)
        start = base[origin]
        size = np.exp(rng.uniform(np.log(cfg.step_range[0]), np.log(cfg.step_range[1]), (k, 1)))
        direction = rng.normal(size=(k, m))
        direction /= np.linalg.norm(direction, axis=1, keepdims=True)
        return np.clip(start + size * direction * width * np.sqrt(m), low, high), origin

    def _face_or_expansion_step(self, ctx: ExplorationContext) -> tuple[CommandProposal, float, float] | None:
        """The due expansion step: a face step when ``face_share``'s accumulator says so, else the usual one."""
        self._face_accumulator += self.config.face_share
        if self._face_accumulator >= 1.0 and not ctx.n_parameters:
            self._face_accumulator -= 1.0
            return self._face_step(ctx)
        return self._expansion_step(ctx, gain=self.config.gain)

    @torch.no_grad()
    def _face_step(self, ctx: ExplorationContext) -> tuple[CommandProposal, float, float]:
        """A command on a face of ``U`` far from every tried command (``face_share``): its value and predicted
        gain are NaN (no prediction is trusted there, so the trust region does not adapt to it).

        Why (measured on sim-arm, docs/learned-settings.md): the parts of X a run misses at 600 points (the
        tip of the lower tail, the top edge) are reached by commands with one or two inputs at a limit, 1.6-9
        length-scales from every tried command, where ``s(u) ~ 0.9-1``: outside any trust region, and the
        steps inside it approach such a face only by a chain of successes. Monotone actuators (a muscle, a
        pneumatic chamber) put the extremes of X at the faces of U; choosing the candidate farthest from the
        data in U (the fill distance of the commands) spreads the face steps over the faces.
        """
        base = ctx.inverse.predict(as_tensor(ctx.data_x, ctx.device)).cpu().numpy()
        low, high = ctx.limits.low_array, ctx.limits.high_array
        rng, k, m = ctx.rng, self.config.candidates, base.shape[1]
        cand = base[rng.integers(0, len(base), k)].copy()
        rows = np.arange(k)
        for snap in range(2):  # one input at a limit, and in half the candidates a second one
            inputs, upper = rng.integers(0, m, k), rng.integers(0, 2, k).astype(bool)
            chosen = rows if snap == 0 else rows[rng.integers(0, 2, k).astype(bool)]
            cand[chosen, inputs[chosen]] = np.where(upper[chosen], high[inputs[chosen]], low[inputs[chosen]])
        tried = np.asarray(ctx.data_u, dtype=np.float64).reshape(-1, m)
        if ctx.unsettled_u is not None and len(ctx.unsettled_u):
            tried = np.concatenate([tried, np.asarray(ctx.unsettled_u, dtype=np.float64).reshape(-1, m)])
        distance = self._command_distance(ctx, cand, tried)
        best = int(np.argmax(distance))
        phi = ctx.forward.predict(as_tensor(cand[best][None], ctx.device)).cpu().numpy()[0]
        return CommandProposal(u=cand[best].copy(), predicted_x=phi), float("nan"), float("nan")

    @staticmethod
    def _command_distance(ctx: ExplorationContext, cand: np.ndarray, tried: np.ndarray) -> np.ndarray:
        """Distance of each candidate from the nearest of ``tried`` commands, in kernel length-scales.

        Taken in the forward model's kernel coordinates (squared distances averaged over the outputs); a
        forward model without them is measured in inputs scaled so that one unit is a fifth of each input's
        width.
        """
        if isinstance(ctx.forward, HasKernelCoordinates):
            z_cand = np.asarray(ctx.forward.kernel_coordinates(cand))  # (d, K, m)
            z_tried = np.asarray(ctx.forward.kernel_coordinates(tried))  # (d, F, m)
        else:
            scale = 0.2 * (ctx.limits.high_array - ctx.limits.low_array)
            z_cand, z_tried = (cand / scale)[None], (tried / scale)[None]
        sq = np.zeros((z_cand.shape[1], z_tried.shape[1]))
        for zc, zt in zip(z_cand, z_tried, strict=True):  # over outputs (d is small)
            sq += np.sum(zc**2, 1)[:, None] + np.sum(zt**2, 1)[None, :] - 2.0 * zc @ zt.T
        nearest: np.ndarray = np.sqrt(np.maximum(sq.min(axis=1) / len(z_cand), 0.0))
        return nearest

    @torch.no_grad()
    def _expansion_step(
        self, ctx: ExplorationContext, gain: Literal["predicted", "lower-bound"]
    ) -> tuple[CommandProposal, float, float] | None:
        """The best candidate command by ``gain``, its gain and its predicted gain in fill distance (m), or
        ``None`` if no candidate qualifies."""
        if len(ctx.data_x) == 0:
            return None
        # steps from the inverse's own commands for the reached configurations: the new command stays
        # near the manifold pi(X) the inverse uses, so what it finds extends that manifold
        base = ctx.inverse.predict(as_tensor(ctx.data_x, ctx.device)).cpu().numpy()
        if self.config.step_from == "inverse+data" and len(ctx.data_u):
            base = np.concatenate([base, np.asarray(ctx.data_u, dtype=np.float64)], axis=0)
        cand, origin = self._candidates(ctx, base)
        phi, s = ctx.forward.predict_with_error_scale(as_tensor(cand, ctx.device))
        if ctx.n_parameters:  # target-space rows (phi, p): a step keeps the task parameters of its start row
            k = ctx.n_parameters
            rows = origin % len(ctx.data_x)  # base rows: pi(x_i), then (step_from) u_i
            phi = torch.cat([phi, as_tensor(ctx.data_x[rows, -k:], ctx.device)], dim=1)
        keep = np.flatnonzero(s.max(dim=1).values.cpu().numpy() <= self._trust_limit)
        if not keep.size:
            return None
        cand, phi_np = cand[keep], phi.cpu().numpy()[keep]
        settles = self._away_from_unsettled(ctx, cand)
        if not settles.any():
            return None
        keep, cand, phi_np = keep[settles], cand[settles], phi_np[settles]
        for preferred in (self._inside_box, self._allowed_by_history):  # soft rules: dropped if none meets one
            mask = preferred(ctx, phi_np)
            if mask.any():
                keep, cand, phi_np = keep[mask], cand[mask], phi_np[mask]
        predicted = min_distance(phi_np, ctx.filled_points())  # a batch's pending targets count as data
        value = predicted
        if gain == "lower-bound":  # (5.53) for a command: the gain surely made
            bound = ErrorBound.of(ctx.beta, len(ctx.beta), getattr(ctx, "floor", None))
            value = predicted - bound.norm(s[torch.as_tensor(keep, device=s.device)]).cpu().numpy()
        best = int(np.argmax(value))
        proposal = CommandProposal(u=cand[best].copy(), predicted_x=phi_np[best].copy())
        return proposal, float(value[best]), float(predicted[best])

    @staticmethod
    def _allowed_by_history(ctx: ExplorationContext, phi: np.ndarray) -> np.ndarray:
        """Mask of candidates whose predicted outcome keeps ``d_T`` from the recent targets (5.83c)."""
        return ctx.history_allows(phi)

    def _inside_box(self, ctx: ExplorationContext, phi: np.ndarray) -> np.ndarray:
        """Mask of candidates whose predicted outcome lies in the bounding box (``explorer.box_only``).

        The plant declares a box that contains every reachable outcome (Def. 5.37), so a prediction
        outside it is an extrapolation artefact, wrong by at least its distance to the box; ranked by
        predicted gain such candidates win *because* they are wrong (on sim-arm 22-37 % of the
        expansion steps of the runs that stayed small, 5-10 % of the others, docs/results.md).
        """
        if not self.config.box_only:
            return np.ones(len(phi), dtype=bool)
        box = ctx.bounding_box
        inside: np.ndarray = np.all((phi >= box.low_array) & (phi <= box.high_array), axis=1)
        return inside

    def _away_from_unsettled(self, ctx: ExplorationContext, cand: np.ndarray) -> np.ndarray:
        """Mask of candidates at least ``unsettled_radius`` length-scales from every unsettled command.

        Distances are taken in the forward model's kernel coordinates (squared distances averaged
        over the outputs); a forward model without them is measured in inputs scaled so that one
        unit is a fifth of each input's width.
        """
        failed = ctx.unsettled_u
        radius = self.config.unsettled_radius
        if failed is None or len(failed) == 0 or radius <= 0:
            return np.ones(len(cand), dtype=bool)
        mask: np.ndarray = self._command_distance(ctx, cand, np.asarray(failed)) >= radius
        return mask

    # ------------------------------------------------------------------ state
    def state_dict(self) -> StateDict:
        return {
            "accumulator": np.asarray(self._accumulator),
            "outcomes": np.asarray(self._outcomes, dtype=bool),
            "pending_n": np.asarray(self._pending_n, dtype=np.int64),
            "pending_u": np.stack(self._pending_u) if self._pending_u else np.zeros((0, 0)),
            "target_outcomes": np.asarray(self._target_outcomes, dtype=bool),
            "pending_targets": np.asarray([self._pending_targets, self._pending_target_start], dtype=np.int64),
            "follow_ups": np.stack(self._follow_ups) if self._follow_ups else np.zeros((0, 0)),
            "consolidate_accumulator": np.asarray(self._consolidate_accumulator),
            "pending_gain": np.asarray(self._pending_gain, dtype=np.float64),
            "trust_limit": np.asarray(self._trust_limit),
            "face_accumulator": np.asarray(self._face_accumulator),
        }

    def load_state_dict(self, state: Mapping[str, np.ndarray]) -> None:
        if not state:
            return
        self._accumulator = float(np.asarray(state["accumulator"]))
        self._outcomes = [bool(v) for v in np.asarray(state["outcomes"]).reshape(-1)]
        if "pending_n" in state:
            self._pending_n = [int(v) for v in np.asarray(state["pending_n"]).reshape(-1)]
            rows = np.asarray(state["pending_u"], dtype=np.float64)
            self._pending_u = [row.copy() for row in rows.reshape(len(self._pending_n), -1)] if self._pending_n else []
            if "target_outcomes" in state:
                self._target_outcomes = [bool(v) for v in np.asarray(state["target_outcomes"]).reshape(-1)]
                self._pending_targets, self._pending_target_start = (
                    int(v) for v in np.asarray(state["pending_targets"]).reshape(2)
                )
            follow_ups = np.asarray(state.get("follow_ups", np.zeros((0, 0))), dtype=np.float64)
            self._follow_ups = [row.copy() for row in follow_ups] if follow_ups.size else []
            self._consolidate_accumulator = float(np.asarray(state.get("consolidate_accumulator", 0.0)))
            gains = np.asarray(state.get("pending_gain", np.full(len(self._pending_n), np.nan)), dtype=np.float64)
            self._pending_gain = [float(v) for v in gains.reshape(-1)]
            self._trust_limit = float(np.asarray(state.get("trust_limit", self.config.uncertainty_limit)))
            self._face_accumulator = float(np.asarray(state.get("face_accumulator", 0.0)))
        else:  # a checkpoint of an older version: one pending step, scored by its data index
            pending = int(np.asarray(state["pending"]))
            self._pending_n = [pending] if pending >= 0 else []
            self._pending_u = [np.full(1, np.nan)] if pending >= 0 else []
