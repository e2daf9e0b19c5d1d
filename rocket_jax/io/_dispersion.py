"""Files of a dispersion ensemble: the draws (`dispersion.npz`) and the tornado plot."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ._files import _save_npz, pyplot, save_figure

TORNADO_VARIABLES = ("X_m", "vX_m_s", "Y_m", "Z_m")
"""The outputs of the tornado plot's panels (at the attribution's time)."""
UNITS = {"X_m": "m", "Y_m": "m", "Z_m": "m", "vX_m_s": "m/s", "vY_m_s": "m/s", "vZ_m_s": "m/s"}


def write_draws(path: str | os.PathLike, result) -> Path:
    """`dispersion.npz`: `parameters` (K,), `draws` (n, K) [each parameter's unit] and
    `usable` (n,) bool: the realizations in the statistics and, in order, in `slices.npz`."""
    return _save_npz(
        Path(path),
        parameters=np.asarray(result.dispersed),
        draws=result.draws,
        usable=result.usable,
    )


def plot_tornado(path: str | os.PathLike, attribution, variables=TORNADO_VARIABLES) -> Path:
    """PNG: per output, the linearized one-sigma swing |dy/dp_k| std(p_k) of each input
    (largest on top, with its variance share), a bar for what the inputs leave
    unexplained, sqrt(max(V_MC - V_lin, 0)) (side loads and curvature), and the Monte
    Carlo std as a dashed line."""
    variables = [
        name
        for name in variables
        if attribution.monte_carlo_variance[attribution.variables.index(name)] > 0
    ] or list(variables[:1])
    plt = pyplot()
    fig, axes = plt.subplots(
        len(variables),
        1,
        figsize=(7.5, 1.2 + 1.1 * len(variables) * (1 + 0.25 * len(attribution.parameters))),
        squeeze=False,
    )
    std_p = np.sqrt(attribution.parameter_variance)
    for ax, name in zip(axes[:, 0], variables, strict=True):
        i = attribution.variables.index(name)
        swing = np.abs(attribution.derivative[i]) * std_p
        order = np.argsort(swing)
        labels = [
            f"{attribution.parameters[k]} ({_percent(attribution.share[i, k])})" for k in order
        ]
        unexplained = np.sqrt(
            max(attribution.monte_carlo_variance[i] - attribution.linearized_variance[i], 0.0)
        )
        values = [*swing[order]]
        labels = ["not explained linearly", *labels]
        values = [unexplained, *values]
        colors = ["0.6"] + ["tab:blue"] * len(order)
        y = np.arange(len(values))
        ax.barh(y, values, left=0.0, color=colors, height=0.6)
        ax.barh(y, [-v for v in values], left=0.0, color=colors, height=0.6, alpha=0.5)
        mc = np.sqrt(attribution.monte_carlo_variance[i])
        for sign in (-1, 1):
            ax.axvline(sign * mc, color="black", ls="--", lw=1)
        ax.set_yticks(y, labels)
        ax.axvline(0.0, color="black", lw=0.8)
        unit = UNITS.get(name, "")
        ax.set_title(
            f"{name} at t = {attribution.time:g} s: Monte Carlo std {mc:.4g} {unit} "
            f"(dashed), linearized {np.sqrt(attribution.linearized_variance[i]):.4g} {unit}",
            fontsize=9,
        )
        ax.grid(alpha=0.3, axis="x")
    axes[-1, 0].set_xlabel("one-sigma swing of the output (linearized, AD derivatives)")
    fig.suptitle(
        f"Variance attribution: N = {attribution.n} realizations, derivatives averaged over "
        f"{attribution.m}",
        fontsize=10,
    )
    return save_figure(fig, path, dpi=110)


def _percent(share) -> str:
    return "n/a" if not np.isfinite(share) else f"{100 * share:.1f} %"
