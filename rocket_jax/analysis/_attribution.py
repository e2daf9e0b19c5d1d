"""Variance attribution of a dispersion ensemble: which uncertain input drives each output.

For an output y (a state variable at one time) and dispersed inputs p_k, the linearized
(first-order) variance is

    V_lin = sum_k <(dy/dp_k)^2> var(p_k),

with <(dy/dp_k)^2> the square of the AD derivative averaged over m realizations
(`ensemble._derivatives`) and var(p_k) the sample variance of the draws; the share of
input k is its term over V_lin. The average is over squares, not the square of the
average: with side loads on, a derivative such as dY/dp changes sign from one side-load
path to the next, and sum_k <(dy/dp_k)^2> var(p_k) is then the first-order part of
E[Var(y | side loads)], the variance the inputs add on top of the side loads (law of
total variance); the square of the mean derivative would miss it. Where the derivative is
the same in every realization (side loads off, a nearly linear flight), the two agree.
Beside it: the Monte Carlo variance V_MC of y over the usable realizations, and an
ordinary least-squares fit y ~ b_0 + sum_k b_k p_k on the same samples, whose shares
b_k^2 var(p_k) / sum_j b_j^2 var(p_j) are what a sample-based sensitivity model reports.
V_MC - V_lin is what the inputs do not explain linearly: the side loads, and curvature.
(`docs/dispersion.md#variance-attribution`.)

Standard errors: of a mean over the m differentiated realizations, their sample std /
sqrt(m); of V_MC, that of a sample variance from the fourth central moment m_4,
sqrt((m_4 - V^2 (N - 3) / (N - 1)) / N) (`core._moments.Moments.variance_stderr`, the
same as the ensemble's standard error of a std); of V_lin,
sqrt(sum_k (var(p_k) se(<(dy/dp_k)^2>))^2) (the draws' variances taken as known).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..core._moments import Moments
from ..ensemble._derivatives import dispersion_derivatives
from ..ensemble._result import EnsembleResult
from ..integrate._grid import TimeGrid
from ..model._dispersion import Dispersion
from ..model._sideload import SideLoadSpec
from ..model._state import VARIABLES

DEFAULT_GRADIENT_REALIZATIONS = 100
"""Realizations whose AD derivatives are averaged (one compiled block)."""


@dataclasses.dataclass(frozen=True)
class Attribution:
    """The variance attribution at one time (arrays over variables V = 12 and inputs K).

    **Fields:** `time` [s], `parameters` (K names), `variables` (V names), `n` (usable
    realizations), `m` (differentiated realizations), `parameter_variance` (K,),
    `derivative`, `derivative_stderr` (V, K) [output unit / input unit]: the mean AD
    derivative; `mean_square_derivative` (V, K): <(dy/dp_k)^2>,
    `monte_carlo_variance`, `monte_carlo_variance_stderr`, `linearized_variance`,
    `linearized_variance_stderr` (V,), `share` (V, K; NaN where V_lin = 0),
    `regression_coefficient`, `regression_share` (V, K), `regression_r2` (V,).
    """

    time: float
    parameters: tuple[str, ...]
    variables: tuple[str, ...]
    n: int
    m: int
    parameter_variance: np.ndarray
    derivative: np.ndarray
    derivative_stderr: np.ndarray
    mean_square_derivative: np.ndarray
    monte_carlo_variance: np.ndarray
    monte_carlo_variance_stderr: np.ndarray
    linearized_variance: np.ndarray
    linearized_variance_stderr: np.ndarray
    share: np.ndarray
    regression_coefficient: np.ndarray
    regression_share: np.ndarray
    regression_r2: np.ndarray


def _shares(terms: np.ndarray) -> np.ndarray:
    total = terms.sum(axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(total > 0, terms / np.where(total > 0, total, 1.0), np.nan)


def attribute_variance(
    outputs: np.ndarray,
    draws: np.ndarray,
    derivatives: np.ndarray,
    *,
    time: float,
    parameters: tuple[str, ...],
    variables: tuple[str, ...] = VARIABLES,
) -> Attribution:
    """The attribution from samples (no flights: module docstring for the formulas).

    **Arguments:** `outputs` (N, V): the outputs of the usable realizations; `draws`
    (N, K): their draws; `derivatives` (m, V, K): AD Jacobians of m of them; `time` [s];
    the names of the `parameters` (K) and `variables` (V).
    """
    n, m = outputs.shape[0], derivatives.shape[0]
    parameter_variance = draws.var(axis=0, ddof=1)
    derivative, derivative_stderr = _mean_and_stderr(derivatives)
    mean_square, mean_square_stderr = _mean_and_stderr(derivatives**2)
    terms = mean_square * parameter_variance
    linearized = terms.sum(axis=1)
    linearized_stderr = np.sqrt(np.sum((parameter_variance * mean_square_stderr) ** 2, axis=1))
    monte_carlo = Moments.of_samples(outputs)
    coefficient, r2 = _regression(outputs, draws)
    return Attribution(
        time=float(time),
        parameters=tuple(parameters),
        variables=tuple(variables),
        n=n,
        m=m,
        parameter_variance=parameter_variance,
        derivative=derivative,
        derivative_stderr=derivative_stderr,
        mean_square_derivative=mean_square,
        monte_carlo_variance=monte_carlo.variance,
        monte_carlo_variance_stderr=monte_carlo.variance_stderr,
        linearized_variance=linearized,
        linearized_variance_stderr=linearized_stderr,
        share=_shares(terms),
        regression_coefficient=coefficient,
        regression_share=_shares(coefficient**2 * parameter_variance),
        regression_r2=r2,
    )


def _mean_and_stderr(samples: np.ndarray):
    """Mean over the first axis and its standard error, s / sqrt(m) (NaN for one
    sample)."""
    moments = Moments.of_samples(samples, higher=False)
    if moments.count < 2:
        return moments.mean, np.full_like(moments.mean, np.nan)
    return moments.mean, moments.std / np.sqrt(moments.count)


def _regression(outputs: np.ndarray, draws: np.ndarray):
    """OLS slopes (V, K) of every output on the centred draws, and R^2 (V,) (NaN for a
    constant output)."""
    x = draws - draws.mean(axis=0)
    y = outputs - outputs.mean(axis=0)
    slopes, *_ = np.linalg.lstsq(x, y, rcond=None)
    residual = y - x @ slopes
    total = np.sum(y**2, axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        r2 = np.where(total > 0, 1.0 - np.sum(residual**2, axis=0) / total, np.nan)
    return slopes.T, r2


def variance_attribution(
    params,
    result: EnsembleResult,
    dispersion: Dispersion,
    *,
    grid: TimeGrid,
    side_load: SideLoadSpec | None = None,
    gradient_realizations: int = DEFAULT_GRADIENT_REALIZATIONS,
) -> Attribution:
    """The variance attribution of a dispersion ensemble at its last time slice.

    **Arguments:**

    - `params`, `dispersion`, `grid`, `side_load`: as the ensemble was run (default
      side load `SideLoadSpec()`).
    - `result`: its `EnsembleResult` (with at least one time slice: the attribution is
      at the last one; the command line adds the final time).
    - `gradient_realizations`: how many of the first usable realizations are
      differentiated (default 100).

    **Returns:** an `Attribution`.
    """
    if not result.dispersed:
        raise ValueError("the ensemble has no dispersed parameter")
    if not len(result.slices.times):
        raise ValueError("the variance attribution needs a time slice")
    usable = np.flatnonzero(result.usable)
    indices = usable[: max(1, min(gradient_realizations, usable.size))]
    time = float(result.slices.times[-1])
    derivatives = dispersion_derivatives(
        params,
        dispersion,
        result.draws,
        indices,
        seed=result.seed,
        grid=grid,
        side_load=SideLoadSpec() if side_load is None else side_load,
        time=time,
    )
    return attribute_variance(
        result.slices.states[-1],
        result.draws[usable],
        derivatives,
        time=time,
        parameters=result.dispersed,
    )
