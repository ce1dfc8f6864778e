"""Options of the ``krr`` forward model and their conversion to arrays (thesis 4.1, 6.1).

:class:`KrrConfig` is the pydantic model behind ``KernelRidgeForward.Config`` (plugins are
configured through their nested ``Config``); the helpers here turn its scalar-or-list options
into the ``(d, m)`` length-scales and ``(d,)`` regularisers and mean prior the model installs,
and its bounds into the :class:`~aiml_std.forward.hyperfit.FitSettings` of the marginal-likelihood
refits. Pure functions of the config and the problem's sizes: no tensors, no model state.
Errors name the option (``forward.<name>``) as a :class:`~aiml.errors.UsageError`.
"""

from __future__ import annotations

from itertools import pairwise
from typing import Annotated, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator

from aiml.errors import UsageError
from aiml.types import FloatArray
from aiml_std.forward.hyperfit import FitSettings

__all__ = [
    "FiniteFloat",
    "KrrConfig",
    "NonNegativeFloat",
    "PositiveFloat",
    "fit_settings_of",
    "initial_kernel",
    "parse_length_scale",
    "parse_per_output",
]

PositiveFloat = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegativeFloat = Annotated[float, Field(ge=0, allow_inf_nan=False)]
FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]


class KrrConfig(BaseModel):
    """Options of the ``krr`` forward model (thesis 6.1 defaults: l = 0.2, sigma = 1e-3)."""

    model_config = ConfigDict(extra="forbid")

    length_scale: Literal["auto"] | PositiveFloat | list[PositiveFloat] | list[list[PositiveFloat]] = Field(
        "auto",
        description=(
            "Gaussian kernel length-scale l > 0 in units of u: 'auto' = per-input (ARD) length-scales fitted "
            "by marginal likelihood at the points of refit_at (with sigma and the mean prior); or one value "
            "for all inputs, m values (one per input dimension), or d lists of m values (one list per output)"
        ),
    )
    sigma: Literal["auto"] | NonNegativeFloat | list[NonNegativeFloat] = Field(
        "auto",
        description=(
            "regulariser sigma >= 0 of G = K + sigma^2 I (4.12), dimensionless like the kernel matrix "
            "(noise-to-signal ratio); 'auto' = fitted with the length-scales when those are 'auto', else "
            "1e-3 (thesis 6.1); or one value or d values (one per output)"
        ),
    )
    mean_prior: list[FiniteFloat] | None = Field(
        None,
        description=(
            "constant mean prior m_j per output (4.17), d values in x units; None = fitted (generalised "
            "least squares) with the length-scales when those are 'auto', else the centre of the bounding box"
        ),
    )
    error_scale: Literal["rkhs", "gp"] = Field(
        "rkhs",
        description=(
            "'rkhs': s(u) of (4.20), the bound of Thm 4.16; "
            "'gp': sqrt of the Gaussian-process variance (4.42), looser (Prop. 4.20), for comparison; "
            "calibration = 'noise-aware' always uses 'gp'"
        ),
    )
    refactor_every: int = Field(
        200,
        ge=1,
        description="full Cholesky refactorisation from the data every k added points (count, >= 1)",
    )
    refit_at: list[Annotated[int, Field(ge=2)]] = Field(
        [25, 50, 100, 200, 400, 800, 1600, 3200],
        description="data counts n at which the 'auto' hyperparameters are refitted (counts, increasing)",
    )
    length_scale_bounds: tuple[PositiveFloat, PositiveFloat] = Field(
        (0.02, 5.0),
        description="range of fitted length-scales, as fractions of each input's width (-): keeps a "
        "refit from collapsing to white noise or to a constant",
    )
    sigma_bounds: tuple[PositiveFloat, PositiveFloat] = Field(
        (1e-3, 1.0),
        description="range of the fitted regulariser sigma (-); the lower end is the thesis's 1e-3 "
        "(condition numbers ~1e8 in float64)",
    )
    input_warping: bool = Field(
        True,
        description="with length_scale = 'auto': also fit a monotone Kumaraswamy warping w(u) = 1 - (1 - u^a)^b "
        "of each input (scaled to [0, 1]) and use the kernel on w(u): for responses that are steep for small "
        "commands and saturate for large ones (muscle activation); the fit keeps a = b = 1 where none is needed",
    )
    warp_extrapolation: Literal["curved", "linear"] = Field(
        "curved",
        description="with input_warping: how the warping continues beyond the range of the data it was fitted "
        "on (per input, at each refit): 'curved' = the Kumaraswamy curve to the limits; 'linear' = the chord "
        "slope of the warping over the data's range, so unexplored commands are as far, per unit of u, as the "
        "data's average sensitivity says (docs/learned-settings.md, section 1)",
    )
    calibration: Literal["loo", "noise-aware"] = Field(
        "loo",
        description=(
            "how method.beta = 'auto' is chosen: 'loo' = the leave-one-out residuals normalised by their "
            "s (closed form) at method.bound_coverage, times beta_margin; 'noise-aware' = the bound for "
            "noisy observations of Fiedler et al. 2021 (Thm 1) with the GP error scale, the fitted noise "
            "level as R and beta_margin x the fit's RKHS norm (4.16) as B"
        ),
    )
    beta_margin: float = Field(
        1.25,
        ge=1.0,
        le=10.0,
        description="factor (-) on the calibrated beta: leave-one-out residuals are measured at the data, "
        "the bound is used a little away from it",
    )
    delta: float = Field(
        0.05,
        gt=0.0,
        lt=1.0,
        description="calibration = 'noise-aware': probability (-) that the bound fails somewhere (delta)",
    )

    @field_validator("refit_at")
    @classmethod
    def _increasing(cls, value: list[int]) -> list[int]:
        if any(b <= a for a, b in pairwise(value)):
            raise ValueError("must be strictly increasing")
        return value

    @field_validator("length_scale_bounds", "sigma_bounds")
    @classmethod
    def _ordered(cls, value: tuple[float, float]) -> tuple[float, float]:
        if value[0] > value[1]:
            raise ValueError("lower bound above upper bound")
        return value


def fit_settings_of(config: KrrConfig) -> FitSettings:
    """The fit's bounds from the config; a pinned ``sigma`` (its largest value) is kept fixed."""
    lo_l, hi_l = (float(v) for v in config.length_scale_bounds)
    if config.sigma == "auto":
        lo_s, hi_s = (float(v) for v in config.sigma_bounds)
    else:
        lo_s = hi_s = float(np.max(config.sigma))
    return FitSettings(length_scale_bounds=(lo_l, hi_l), sigma_bounds=(lo_s, hi_s), warping=bool(config.input_warping))


def initial_kernel(
    config: KrrConfig, settings: FitSettings, u_width: FloatArray, box_centre: FloatArray, m: int, d: int
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Length-scales ``(d, m)``, regularisers ``(d,)`` and mean prior ``(d,)`` before any data.

    With ``length_scale = 'auto'``: until the first refit, the fit prior's centre (in warped units
    if warping: no warp yet) and ``sigma`` at the lower end of its bounds; otherwise the configured
    values (``sigma = 'auto'``: 1e-3, thesis 6.1). The mean prior defaults to ``box_centre``.
    """
    if config.length_scale == "auto":
        ls = np.tile(settings.prior_length_scale * u_width, (d, 1))
        sigma_value = settings.sigma_bounds[0] if config.sigma == "auto" else config.sigma
        sigma = parse_per_output("sigma", sigma_value, d)
    else:
        ls = parse_length_scale(config.length_scale, m, d)
        sigma = parse_per_output("sigma", 1e-3 if config.sigma == "auto" else config.sigma, d)
    if config.mean_prior is None:
        mean = box_centre.copy()
    else:
        mean = parse_per_output("mean_prior", config.mean_prior, d, scalar_ok=False)
    return ls, sigma, mean


def parse_length_scale(value: float | list[float] | list[list[float]], m: int, d: int) -> FloatArray:
    """Length-scales as a ``(d, m)`` array, or ``UsageError`` naming ``length_scale``."""
    hint = "give one value, m values (one per input) or d lists of m values (one per output)"
    if isinstance(value, int | float):
        return np.full((d, m), float(value))
    if len(value) > 0 and all(isinstance(v, list) for v in value):
        if len(value) != d:
            raise UsageError(
                f"forward.length_scale: got {len(value)} lists but the outcome has d = {d} dimensions ({hint})"
            )
        for j, row in enumerate(value):
            if len(row) != m:
                raise UsageError(
                    f"forward.length_scale[{j}]: got {len(row)} values but the command has m = {m} dimensions ({hint})"
                )
        return np.asarray(value, dtype=np.float64)
    if len(value) != m:
        raise UsageError(
            f"forward.length_scale: got {len(value)} values but the command has m = {m} dimensions ({hint})"
        )
    return np.tile(np.asarray(value, dtype=np.float64), (d, 1))


def parse_per_output(name: str, value: float | list[float], d: int, scalar_ok: bool = True) -> FloatArray:
    """A per-output option as a ``(d,)`` array, or ``UsageError`` naming it."""
    if isinstance(value, int | float):
        if not scalar_ok:
            raise UsageError(f"forward.{name}: expected a list of d = {d} values")
        return np.full(d, float(value))
    if len(value) != d:
        raise UsageError(
            f"forward.{name}: got {len(value)} values but the outcome has d = {d} dimensions "
            f"(give {'one value or ' if scalar_ok else ''}{d} values, one per output)"
        )
    return np.asarray(value, dtype=np.float64)
