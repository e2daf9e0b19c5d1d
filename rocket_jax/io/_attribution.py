"""The variance attribution as `summary.json` entries."""

from __future__ import annotations

from ..analysis._attribution import Attribution
from ._json import json_float


def attribution_summary(attribution: Attribution) -> dict:
    """The `summary.json` entries of an `Attribution` (JSON-able; null where undefined)."""
    parameters, variables = attribution.parameters, attribution.variables

    def table(values):
        return {
            v: {p: json_float(values[i, k]) for k, p in enumerate(parameters)}
            for i, v in enumerate(variables)
        }

    return {
        "time_s": attribution.time,
        "usable_realizations": attribution.n,
        "gradient_realizations": attribution.m,
        "variance_share_at_end": table(attribution.share),
        "regression_share_at_end": table(attribution.regression_share),
        "derivative_at_end": table(attribution.derivative),
        "derivative_stderr_at_end": table(attribution.derivative_stderr),
        "variance_at_end": {
            v: {
                "monte_carlo": json_float(attribution.monte_carlo_variance[i]),
                "monte_carlo_stderr": json_float(attribution.monte_carlo_variance_stderr[i]),
                "linearized": json_float(attribution.linearized_variance[i]),
                "linearized_stderr": json_float(attribution.linearized_variance_stderr[i]),
                "regression_r2": json_float(attribution.regression_r2[i]),
            }
            for i, v in enumerate(variables)
        },
    }
