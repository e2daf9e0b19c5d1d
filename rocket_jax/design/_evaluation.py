"""The controller tuning's objective at one iterate, estimated on the host: its terms
(`TERMS`), J and dJ/dx with their delta-method standard errors (`estimate`, on
`_estimators.from_samples`), and a deterministic penalty added to them (`with_penalty`).
The objective itself is `_control`'s module docstring (`docs/control.md#tuning`).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ._estimators import from_samples

TERMS = {
    "drift": "RMS lateral drift sqrt(<Y^2 + Z^2>) at T [m]",
    "attitude": "RMS attitude error over [0, T] [deg]",
    "gimbal": "RMS gimbal angle over [0, T] [deg]",
    "saturation": "mean squared excess of the commanded gimbal over its limit [deg^2]",
}
"""The objective's terms, in the order of the per-realization quantities q."""
ROOT_OF_MEAN = np.array([True, True, True, False])
"""Which terms are the root of their mean (the RMS ones), in the order of `TERMS`."""


@dataclasses.dataclass(frozen=True)
class Evaluation:
    """J and its terms at one iterate, with standard errors.

    **Fields:** `values` (P,) of the tuned fields; `objective` J and `objective_stderr`;
    `terms` and `terms_stderr` (4,) in the order of `TERMS`; `gradient` and
    `gradient_stderr` (P,) of dJ/d ln(value) (`None` for values only); `unstable`, a
    list of (realization, time [s]) that diverged; `n`; `penalty`, the objective's
    deterministic penalty, included in J (`None` without one).
    """

    values: np.ndarray
    objective: float
    objective_stderr: float
    terms: np.ndarray
    terms_stderr: np.ndarray
    gradient: np.ndarray | None
    gradient_stderr: np.ndarray | None
    unstable: list
    n: int
    penalty: float | None = None


def with_penalty(evaluation: Evaluation, value: float, gradient) -> Evaluation:
    """`evaluation` with a deterministic penalty `value` (and its `gradient` in x) added to
    J (and dJ/dx); their standard errors are unchanged."""
    total = evaluation.gradient
    if total is not None:
        total = total + np.asarray(gradient, dtype=float)
    return dataclasses.replace(
        evaluation, objective=evaluation.objective + value, gradient=total, penalty=value
    )


def estimate(q, dq, weights, values, unstable) -> Evaluation:
    """The `Evaluation` of J = sum_k w_k g_k(mean q_k) from the per-realization q (n, 4)
    and, unless `None`, dq/dx (n, 4, P), by the delta method (`_estimators.from_samples`)."""
    found = from_samples(q, dq, weights, ROOT_OF_MEAN)
    return Evaluation(
        values=np.asarray(values, dtype=float),
        objective=found.value,
        objective_stderr=found.value_stderr,
        terms=found.terms,
        terms_stderr=found.terms_stderr,
        gradient=found.gradient,
        gradient_stderr=found.gradient_stderr,
        unstable=unstable,
        n=q.shape[0],
    )
