"""Nozzle exit area-ratio study: sweep, tangents, optax optimisation and a Pareto front.

The design variable is the exit area ratio eps = A_e / A_t at fixed throat radius and
chamber conditions, so R_e = r_t sqrt(eps); optimisation runs on x = ln eps (a scale-free
step, eps > 1 for every x). Derivatives come from forward-mode AD along
dR_e/dx = R_e / 2 (`design.estimates_along`): one pass gives every objective's
derivative.

Trade-off (maximised): J_lambda(eps) = mean altitude at T - lambda * RMS lateral
displacement at T [m], lambda in m of altitude per m of lateral spread. Sweeping lambda
traces the front of (mean altitude, RMS lateral) that the area ratio can reach.
"""

from __future__ import annotations

import dataclasses
import math

import jax.numpy as jnp
import numpy as np
import optax

from ..core._progress import AbstractProgressMeter, NoProgressMeter
from ..ensemble._executor import AbstractExecutor
from ..model._fields import with_value
from ..model._params import ParameterError, RocketParams
from . import _objectives as design

DEFAULT_AREA_RATIOS = tuple(float(e) for e in np.arange(5.0, 40.0 + 1e-9, 2.5))
"""The sweep's area ratios: 5 to 40 in steps of 2.5."""
DEFAULT_LAMBDAS = (0.0, 0.1, 1.0)
"""Default trade-off weights lambda [m altitude per m RMS lateral]."""
DEFAULT_STEPS = 15
"""Default number of Adam steps."""


def with_area_ratio(params: RocketParams, area_ratio: float) -> RocketParams:
    """`params` with R_e = r_t sqrt(area_ratio) (throat and chamber unchanged)."""
    if not (math.isfinite(area_ratio) and area_ratio > 1.0):
        raise ParameterError(f"area ratio {area_ratio} is not allowed: it must be finite and > 1")
    throat = float(params.nozzle.throat_radius)
    return with_value(params, "nozzle.exit_radius", throat * math.sqrt(area_ratio))


def log_area_ratio_direction(params: RocketParams) -> RocketParams:
    """d params / d ln(eps) at fixed throat: dR_e = R_e / 2, nothing else moves."""
    return design.parameter_direction(
        params, "nozzle.exit_radius", 0.5 * float(params.nozzle.exit_radius)
    )


def evaluate_area_ratio(
    params: RocketParams,
    study: design.Study,
    area_ratio: float,
    executor: AbstractExecutor | None = None,
):
    """Objectives and their derivatives d/d(ln eps) at one area ratio (two dicts;
    `executor`: where the blocks run, see `design.evaluate_objectives`)."""
    config = with_area_ratio(params, area_ratio)
    estimates = design.estimates_along(config, log_area_ratio_direction(config), study, executor)
    values = {name: estimate.value for name, estimate in estimates.items()}
    return values, {name: estimate.derivative for name, estimate in estimates.items()}


def tradeoff(values: dict, lam: float) -> float:
    """J_lambda = mean altitude - lambda * RMS lateral displacement [m] (values or
    derivatives)."""
    return values["mean_altitude"] - lam * values["rms_lateral"]


@dataclasses.dataclass(frozen=True)
class Sweep:
    """Objectives over area ratios. **Fields:** `area_ratio` (K,); `values` and
    `derivatives` (d / d eps), dicts of (K,) arrays keyed by objective."""

    area_ratio: np.ndarray
    values: dict
    derivatives: dict

    def best(self, lam: float) -> float:
        """The swept area ratio of largest J_lambda."""
        return float(self.area_ratio[np.argmax(tradeoff(self.values, lam))])


def area_ratio_sweep(
    params: RocketParams,
    study: design.Study,
    area_ratios=DEFAULT_AREA_RATIOS,
    progress: AbstractProgressMeter | None = None,
    executor: AbstractExecutor | None = None,
) -> Sweep:
    """Every objective and its AD derivative d/d eps at each of `area_ratios`."""
    ratios = np.asarray(area_ratios, dtype=float)
    values = {name: np.empty(ratios.size) for name in design.OBJECTIVES}
    derivatives = {name: np.empty(ratios.size) for name in design.OBJECTIVES}
    progress = NoProgressMeter() if progress is None else progress
    bar = progress.open(ratios, label="area-ratio sweep")
    for k, ratio in enumerate(bar):
        vals, ders = evaluate_area_ratio(params, study, float(ratio), executor)
        for name in design.OBJECTIVES:
            values[name][k] = vals[name]
            derivatives[name][k] = ders[name] / ratio  # d/d ln eps -> d/d eps
    return Sweep(area_ratio=ratios, values=values, derivatives=derivatives)


@dataclasses.dataclass(frozen=True)
class Optimisation:
    """Adam on x = ln eps maximising J_lambda.

    **Fields:** `lam`; per iterate (the last is the returned optimum): `area_ratio`,
    `objective` J_lambda [m], `gradient` dJ/d ln eps [m]; `values` (every objective at the
    optimum).
    """

    lam: float
    area_ratio: np.ndarray
    objective: np.ndarray
    gradient: np.ndarray
    values: dict

    @property
    def optimum(self) -> float:
        return float(self.area_ratio[-1])


def optimise(
    params: RocketParams,
    study: design.Study,
    lam: float,
    *,
    start: float,
    steps: int = DEFAULT_STEPS,
    learning_rate: float = 0.05,
    bounds=(1.5, 100.0),
    progress: AbstractProgressMeter | None = None,
    executor: AbstractExecutor | None = None,
) -> Optimisation:
    """Maximise J_lambda over eps with `optax.adam` on ln eps, from eps = `start`.

    The learning rate decays exponentially from `learning_rate` to a hundredth of it over
    `steps` (Adam's steps are about the learning rate in x, so the decay lets the iterate
    settle instead of circling the optimum), with momentum b1 = 0.5 instead of 0.9 (on
    this one-dimensional problem it settles about ten times closer in 15 steps: measured
    |dJ/d ln eps| 1.5 m against 12 m at the lambda = 0 optimum); x is kept within
    ln(`bounds`).
    """
    if not (isinstance(steps, int) and steps >= 1):
        raise ParameterError(f"steps = {steps!r} is not allowed: it must be an integer >= 1")
    schedule = optax.exponential_decay(learning_rate, transition_steps=steps, decay_rate=0.01)
    optimiser = optax.adam(schedule, b1=0.5)
    x = jnp.asarray(math.log(start))
    opt_state = optimiser.init(x)
    low, high = math.log(bounds[0]), math.log(bounds[1])
    ratios, objectives, gradients = [], [], []
    progress = NoProgressMeter() if progress is None else progress
    for k in progress.open(range(steps + 1), label=f"optimise lambda={lam:g}"):
        ratio = math.exp(float(x))
        values, derivatives = evaluate_area_ratio(params, study, ratio, executor)
        ratios.append(ratio)
        objectives.append(tradeoff(values, lam))
        gradients.append(tradeoff(derivatives, lam))
        if k == steps:
            continue  # the last iterate is only evaluated
        updates, opt_state = optimiser.update(jnp.asarray(-gradients[-1]), opt_state)
        x = jnp.clip(optax.apply_updates(x, updates), low, high)
    return Optimisation(
        lam=float(lam),
        area_ratio=np.asarray(ratios),
        objective=np.asarray(objectives),
        gradient=np.asarray(gradients),
        values=values,
    )


@dataclasses.dataclass(frozen=True)
class AreaRatioStudy:
    """The whole area-ratio study: the sweep and one optimisation per lambda."""

    sweep: Sweep
    optimisations: tuple[Optimisation, ...]


def run_area_ratio_study(
    params: RocketParams,
    study: design.Study,
    *,
    area_ratios=DEFAULT_AREA_RATIOS,
    lambdas=DEFAULT_LAMBDAS,
    start: float | None = None,
    steps: int = DEFAULT_STEPS,
    learning_rate: float = 0.05,
    progress: AbstractProgressMeter | None = None,
    executor: AbstractExecutor | None = None,
) -> AreaRatioStudy:
    """Sweep `area_ratios`, then optimise J_lambda for each of `lambdas`.

    Each optimisation starts at `start`, by default at the sweep's best area ratio for
    its lambda: the sweep finds the basin, the gradient the optimum within it. (With a
    finite ensemble the sampled J_lambda has small local wiggles where the side-load
    period begins, eps of about 15-20, which can hold a local method started far away.)
    `executor` runs every evaluation's blocks (default the default device; the same
    numbers either way, see `design.evaluate_objectives`).
    """
    result = area_ratio_sweep(params, study, area_ratios, progress, executor)
    optimisations = tuple(
        optimise(
            params,
            study,
            lam,
            start=result.best(lam) if start is None else start,
            steps=steps,
            learning_rate=learning_rate,
            progress=progress,
            executor=executor,
        )
        for lam in lambdas
    )
    return AreaRatioStudy(sweep=result, optimisations=optimisations)
