"""Control authority against the nozzle exit area ratio: a Pareto front of performance
against the gimbal angle needed (`docs/control.md#authority`).

At each exit area ratio eps (throat and chamber fixed, `design._area_ratio`) an ensemble
of N controlled flights to T gives:

- the **mean altitude** X(T) [m], with its standard error;
- the **gimbal angle needed** [deg]: the `quantile` (default 0.997) of the per-realization
  peak commanded angle, arcsin of the largest |u| over both axes and every RK4 step (u
  the sines the PD law asks for before the position limit, `GimbalControl.demand`; with
  `limit_shape = "conical"` the length of u: the cone angle the limit bounds),
  flown with the position limit raised to 30 degrees (`UNLIMITED_DEG`) and hard. A
  flight whose command stays below x is the same, bit for bit, with or without a hard
  limit at x: the clip never acts. (The peak is read at the step ends; the clip also
  acts inside the RK4 stages, so a command that peaks a hair below x at the step ends
  may still meet x within a step.) So P(the limit x acts) = P(peak command >= x), and the 0.997
  quantile is the smallest limit that acts in at most 0.3 % of the flights. (With a
  lagged actuator the angle itself peaks lower than the command, so the ensembles'
  angle-based `saturation_probability` reads lower; the rate limit stays as given.) Its
  interval is the distribution-free order-statistic one
  (`core._intervals.quantile_interval`).

Both come with their derivatives d/d eps, from the realizations' forward-mode AD
tangents along d ln eps (the same tangent as the area-ratio study): the mean altitude's
is the mean of the realizations' derivatives; the quantile's is E[dX/d eps | X = q],
estimated by a local linear regression of the tangents on the peaks over the order
statistics near the quantile, with a bootstrap standard error
(`core._quantile_sensitivity`). The pathwise derivative of the order statistics the
quantile interpolates (the estimate before it) is kept beside it: a single draw of that
conditional mean, whose variance does not fall with N. The points that no other point
beats in both altitude (higher) and gimbal angle (lower) form the front.
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax
import numpy as np

from ..core._errors import ParameterError, check_range
from ..core._intervals import quantile_interval
from ..core._moments import stderr_of_mean
from ..core._progress import AbstractProgressMeter, NoProgressMeter
from ..core._quantile_sensitivity import quantile_derivative
from ..ensemble._executor import AbstractExecutor
from ..model._params import RocketParams
from ._area_ratio import log_area_ratio_direction, with_area_ratio
from ._control import ControlFlight, ControlStudy
from ._study import AbstractStudyJob, per_realization

QUANTILE = 0.997
"""Default quantile of the peak gimbal angle: P(saturation) <= 0.3 %."""
UNLIMITED_DEG = 30.0
"""The position limit [deg] the authority flights use (the largest the model allows)."""
AUTHORITY_AREA_RATIOS = (10.0, 15.0, 17.5, 20.0, 25.0, 30.0)
"""Default area ratios: one without separation, then across the side-load range."""


def _performance(flown: ControlFlight):
    """((X(T) [m], the peak commanded gimbal angle [deg]), the divergence time [s]): the
    peak is arcsin of the largest |u| over both axes and every step, u the sines the PD
    law asks for before the position limit (at most 30 degrees, where the command
    stops)."""
    return flown.performance, flown.diverged


@eqx.filter_jit
@eqx.debug.assert_max_traces(max_traces=None)
def _block_authority(params, direction, study: ControlStudy, first):
    """((X(T), peak) (b, 2), their derivatives along `direction` (b, 2), divergence
    times (b,), valid (b,)) of one block."""
    indices, valid = study.realizations.block_indices(first)

    def one(index):
        primal, tangent = eqx.filter_jvp(
            lambda p: _performance(study.outcome(p, index)), (params,), (direction,)
        )
        return primal[0], tangent[0], primal[1]

    return (*jax.vmap(one)(indices), valid)


class _AuthorityJob(AbstractStudyJob):
    params: RocketParams
    direction: RocketParams
    study: ControlStudy

    def block(self, first):
        return _block_authority(self.params, self.direction, self.study, first)


@dataclasses.dataclass(frozen=True)
class AuthorityPoint:
    """Performance and authority at one area ratio (module docstring).

    **Fields:** `area_ratio`; `mean_altitude` [m], `mean_altitude_stderr`,
    `mean_altitude_derivative` [m per unit eps] and its standard error;
    `gimbal_needed` [deg] (the `quantile` of the peak commanded angles), `gimbal_needed_interval`
    (95 %, `None` ends where N cannot give them), `gimbal_needed_derivative` [deg per
    unit eps] (the consistent estimate, module docstring) with its
    `gimbal_needed_derivative_stderr` (bootstrap) and `gimbal_needed_derivative_pathwise`
    (at the order statistics alone); `peak_max` [deg]; `capped`, the realizations whose
    command reached the 30-degree cap (the quantile is a lower bound once it is among
    them); `unstable` (realization, time [s]) pairs, whose flights still count; `n`.
    """

    area_ratio: float
    mean_altitude: float
    mean_altitude_stderr: float
    mean_altitude_derivative: float
    mean_altitude_derivative_stderr: float
    gimbal_needed: float
    gimbal_needed_interval: tuple
    gimbal_needed_derivative: float
    gimbal_needed_derivative_stderr: float
    gimbal_needed_derivative_pathwise: float
    peak_max: float
    capped: int
    quantile: float
    unstable: list
    n: int


def unlimited(params: RocketParams) -> RocketParams:
    """`params` with the gimbal's position limit at `UNLIMITED_DEG`, hard (a smooth
    limit would change every flight, `GimbalControl`)."""
    if params.control is None:
        raise ParameterError(
            "the authority study needs a controller: add a [control] table "
            "(e.g. examples/gimbal.toml)",
            field="control",
        )
    control = dataclasses.replace(params.control, max_angle_deg=UNLIMITED_DEG, limits="hard")
    return dataclasses.replace(params, control=control)


def flights(
    params: RocketParams,
    study: ControlStudy,
    area_ratio: float,
    executor: AbstractExecutor | None = None,
):
    """Per realization at `area_ratio`, the limit at `UNLIMITED_DEG`: (X(T) [m], peak
    commanded angle [deg]) (n, 2), their derivatives d/d eps (n, 2) and the divergence
    times (n,)."""
    config = with_area_ratio(unlimited(params), area_ratio)
    job = _AuthorityJob(params=config, direction=log_area_ratio_direction(config), study=study)
    values, tangents, diverged = per_realization(job, executor)
    return values, tangents / area_ratio, diverged


def control_authority_at(
    params: RocketParams,
    study: ControlStudy,
    area_ratio: float,
    quantile: float = QUANTILE,
    executor: AbstractExecutor | None = None,
) -> AuthorityPoint:
    """The `AuthorityPoint` of `params` at exit area ratio `area_ratio` (`executor`:
    where the blocks run, default every local device)."""
    check_range("quantile", quantile, gt=0.0, lt=1.0)
    values, tangents, diverged = flights(params, study, area_ratio, executor)
    altitude, peaks = values[:, 0], values[:, 1]
    needed = quantile_derivative(peaks, tangents[:, 1], quantile)
    interval = quantile_interval(peaks, quantile)
    unstable = [(int(i), float(diverged[i])) for i in np.flatnonzero(np.isfinite(diverged))]
    return AuthorityPoint(
        area_ratio=float(area_ratio),
        mean_altitude=float(altitude.mean()),
        mean_altitude_stderr=float(stderr_of_mean(altitude)),
        mean_altitude_derivative=float(tangents[:, 0].mean()),
        mean_altitude_derivative_stderr=float(stderr_of_mean(tangents[:, 0])),
        gimbal_needed=needed.quantile,
        gimbal_needed_interval=(interval["lower"], interval["upper"]),
        gimbal_needed_derivative=needed.derivative,
        gimbal_needed_derivative_stderr=needed.stderr,
        gimbal_needed_derivative_pathwise=needed.pathwise,
        peak_max=float(peaks.max()),
        capped=int(np.sum(peaks >= UNLIMITED_DEG * (1.0 - 1e-12))),
        quantile=float(quantile),
        unstable=unstable,
        n=int(peaks.size),
    )


@dataclasses.dataclass(frozen=True)
class AuthoritySweep:
    """`AuthorityPoint`s over area ratios, and the indices of the front."""

    points: tuple[AuthorityPoint, ...]

    @property
    def front(self) -> list[int]:
        """Indices of the points no other point beats in both altitude and angle; points
        with diverged realizations or a non-finite value take no part."""
        alt = np.array([p.mean_altitude for p in self.points])
        angle = np.array([p.gimbal_needed for p in self.points])
        usable = (
            np.isfinite(alt) & np.isfinite(angle) & np.array([not p.unstable for p in self.points])
        )
        alt, angle = np.where(usable, alt, -np.inf), np.where(usable, angle, np.inf)
        return [
            i
            for i in range(alt.size)
            if usable[i]
            and not np.any(
                (alt >= alt[i]) & (angle <= angle[i]) & ((alt > alt[i]) | (angle < angle[i]))
            )
        ]


def control_authority_sweep(
    params: RocketParams,
    study: ControlStudy,
    area_ratios=AUTHORITY_AREA_RATIOS,
    quantile: float = QUANTILE,
    progress: AbstractProgressMeter | None = None,
    executor: AbstractExecutor | None = None,
) -> AuthoritySweep:
    """`control_authority_at` at each of `area_ratios`."""
    if not len(area_ratios):
        raise ParameterError("give at least one area ratio")
    for ratio in area_ratios:
        with_area_ratio(params, ratio)  # bad ratios fail before any work
    progress = NoProgressMeter() if progress is None else progress
    points = tuple(
        control_authority_at(params, study, float(ratio), quantile, executor)
        for ratio in progress.open(list(area_ratios), label="authority sweep")
    )
    return AuthoritySweep(points)
