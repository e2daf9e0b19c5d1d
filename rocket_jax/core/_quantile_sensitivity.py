"""The derivative of a quantile with respect to a design parameter, estimated so that it
converges (`docs/control.md#authority`). NumPy only.

For X(theta) with pathwise derivative D = dX/dtheta, the q-quantile's derivative is
dq/dtheta = E[D | X = q] (Hong, "Estimating quantile sensitivities", Operations
Research 57(1), 2009). The pathwise derivative of the sample quantile, D at the one or
two order statistics the quantile interpolates, is a single draw of that conditional
mean: its variance does not fall with N. This module averages instead, over a window of
the `window` order statistics nearest the quantile's rank (default
`default_window(N)` = round(sqrt(N)), at least `MIN_WINDOW`: more ranks as N grows,
a shrinking share of them), by a local linear regression of D on X evaluated at the
sample quantile. The regression removes the first-order bias of a window that is not
centred on the quantile in X, as a window in the tail is (it is clipped at the largest
value). Where D is a function of X alone (X = a(theta) Z: D = (a'/a) X) the estimate is
exact at the sample quantile, and its error falls as 1/sqrt(N); where D scatters about
its conditional mean, as 1/sqrt(window).

The standard error comes from the bootstrap: the estimator recomputed on `resamples`
resamples of the pairs (X_i, D_i), drawn with a fixed seed (the same numbers on every
run), so it carries both the quantile's uncertainty and D's scatter.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

MIN_WINDOW = 10
"""The fewest order statistics the regression uses (all of them for smaller samples)."""
RESAMPLES = 400
"""Bootstrap resamples for the standard error."""
BOOTSTRAP_ELEMENTS = 2_000_000
"""Resampled values held at once (resamples are drawn in chunks of this size)."""


@dataclasses.dataclass(frozen=True)
class QuantileDerivative:
    """The q-quantile of X and its derivative (module docstring).

    **Fields:** `quantile` (NumPy's linear interpolation); `derivative`, its
    `stderr` (bootstrap; NaN below 3 samples) and `pathwise` (the derivative of the
    order statistics the quantile interpolates: the estimate before this one, for
    comparison); `window`, the order statistics used; `n`.
    """

    quantile: float
    derivative: float
    stderr: float
    pathwise: float
    window: int
    n: int


def default_window(n: int) -> int:
    """round(sqrt(n)), at least `MIN_WINDOW`, at most n."""
    return min(n, max(MIN_WINDOW, round(math.sqrt(n))))


def _window_start(n: int, q: float, window: int) -> int:
    """The first rank of the `window` order statistics nearest the position (n - 1) q."""
    start = round((n - 1) * q - 0.5 * (window - 1))
    return min(max(start, 0), n - window)


def _estimates(values, derivatives, q: float, window: int) -> np.ndarray:
    """The local linear estimate for each row of `values`, `derivatives` (r, n)."""
    n = values.shape[1]
    order = np.argsort(values, axis=1, kind="stable")
    x = np.take_along_axis(values, order, axis=1)
    d = np.take_along_axis(derivatives, order, axis=1)
    start = _window_start(n, q, window)
    xw, dw = x[:, start : start + window], d[:, start : start + window]
    x_mean, d_mean = xw.mean(axis=1), dw.mean(axis=1)
    spread = ((xw - x_mean[:, None]) ** 2).sum(axis=1)
    moment = ((xw - x_mean[:, None]) * (dw - d_mean[:, None])).sum(axis=1)
    flat = ~(spread > 0.0)  # every value alike: no slope to fit
    slope = np.where(flat, 0.0, moment / np.where(flat, 1.0, spread))
    at = np.quantile(x, q, axis=1)
    return d_mean + slope * (at - x_mean)


def _pathwise(values, derivatives, q: float) -> float:
    """The linear interpolation of the derivatives of the order statistics that
    np.quantile interpolates."""
    order = np.argsort(values, kind="stable")
    position = (values.size - 1) * q
    low = int(math.floor(position))
    high = min(low + 1, values.size - 1)
    weight = position - low
    return float((1.0 - weight) * derivatives[order[low]] + weight * derivatives[order[high]])


def quantile_derivative(
    values,
    derivatives,
    q: float,
    window: int | None = None,
    resamples: int = RESAMPLES,
    seed: int = 0,
) -> QuantileDerivative:
    """The `QuantileDerivative` of the samples `values` (n,) with their pathwise
    derivatives `derivatives` (n,) at quantile `q` in (0, 1).

    **Arguments:**

    - `values`, `derivatives`: X_i and dX_i/dtheta of n realizations.
    - `q`: the quantile.
    - `window`: order statistics in the regression (default `default_window(n)`).
    - `resamples`, `seed`: the bootstrap of the standard error.

    **Returns:** a `QuantileDerivative`.
    """
    values = np.asarray(values, dtype=float)
    derivatives = np.asarray(derivatives, dtype=float)
    if values.ndim != 1 or values.shape != derivatives.shape or values.size == 0:
        raise ValueError("values and derivatives must be 1-d arrays of the same length")
    if not 0.0 < q < 1.0:
        raise ValueError(f"q = {q!r} must lie in (0, 1)")
    n = values.size
    window = default_window(n) if window is None else min(n, max(1, int(window)))
    estimate = float(_estimates(values[None], derivatives[None], q, window)[0])
    stderr = math.nan
    if n >= 3:
        rng = np.random.default_rng(seed)
        per_chunk = max(1, BOOTSTRAP_ELEMENTS // n)
        again = []
        for first in range(0, resamples, per_chunk):
            rows = rng.integers(0, n, size=(min(per_chunk, resamples - first), n))
            again.append(_estimates(values[rows], derivatives[rows], q, window))
        stderr = float(np.std(np.concatenate(again), ddof=1))
    return QuantileDerivative(
        quantile=float(np.quantile(values, q)),
        derivative=estimate,
        stderr=stderr,
        pathwise=_pathwise(values, derivatives, q),
        window=window,
        n=n,
    )
