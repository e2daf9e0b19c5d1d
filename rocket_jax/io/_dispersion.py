"""Dispersions in and out: the distributions of a parameter file's `[dispersion]` table
and of `--disperse`, and the files of a dispersion ensemble: the draws (`dispersion.npz`),
the tornado and the footprint plots."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..core._errors import ParameterError
from ..model._dispersion import DISTRIBUTIONS, AbstractDistribution
from ._files import _save_npz, pyplot, save_figure

ARGUMENTS = {
    "normal": ("std", "mean"),
    "truncnormal": ("std", "low", "high", "mean"),
    "uniform": ("low", "high"),
    "lognormal": ("sigma", "median"),
}
"""Each distribution's numbers, in the order `--disperse` takes them (last optional ones
may be left out: `mean`, `median`)."""

TORNADO_VARIABLES = ("X_m", "vX_m_s", "Y_m", "Z_m")
"""The outputs of the tornado plot's panels (at the attribution's time)."""
UNITS = {"X_m": "m", "Y_m": "m", "Z_m": "m", "vX_m_s": "m/s", "vY_m_s": "m/s", "vZ_m_s": "m/s"}


def distribution_from_table(name: str, table: dict, source: str) -> AbstractDistribution:
    """The distribution of a parameter file's inline table, e.g.
    `{ distribution = "normal", std = 12.0 }` for field `name`."""
    if not isinstance(table, dict):
        raise ParameterError(
            f"{source}: dispersion {name!r} must be an inline table such as "
            '{ distribution = "normal", std = 12.0 }'
        )
    kind = table.get("distribution")
    if kind not in DISTRIBUTIONS:
        raise ParameterError(
            f"{source}: dispersion {name!r}: distribution = {kind!r} is not allowed: choose "
            f"one of {', '.join(DISTRIBUTIONS)}"
        )
    allowed = ARGUMENTS[kind]
    numbers = {}
    for key, value in table.items():
        if key == "distribution":
            continue
        if key not in allowed:
            raise ParameterError(
                f"{source}: dispersion {name!r}: unknown key {key!r} for {kind}; allowed: "
                f"{', '.join(allowed)}"
            )
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ParameterError(
                f"{source}: dispersion {name!r}: {key} = {value!r} must be a number"
            )
        numbers[key] = float(value)
    return _build(kind, numbers, f"{source}: dispersion {name!r}")


def distribution_from_text(text: str, source: str) -> AbstractDistribution:
    """The distribution of `--disperse`'s right-hand side, e.g. `normal:12` or
    `uniform:6.9e6:7.1e6` (numbers in the order `ARGUMENTS`)."""
    kind, *numbers = text.split(":")
    if kind not in DISTRIBUTIONS:
        raise ParameterError(
            f"{source}: distribution {kind!r} is not allowed: choose one of "
            f"{', '.join(DISTRIBUTIONS)}"
        )
    names = ARGUMENTS[kind]
    required = [n for n in names if n not in ("mean", "median")]
    if not len(required) <= len(numbers) <= len(names):
        usage = ":".join([kind, *(n.upper() for n in required)])
        optional = [n for n in names if n not in required]
        extra = f"[:{optional[0].upper()}]" if optional else ""
        raise ParameterError(f"{source}: expected {usage}{extra}")
    values = {}
    for key, number in zip(names, numbers, strict=False):
        try:
            values[key] = float(number)
        except ValueError:
            raise ParameterError(f"{source}: {key} {number!r} is not a number") from None
    return _build(kind, values, source)


def _build(kind: str, numbers: dict, source: str) -> AbstractDistribution:
    required = [n for n in ARGUMENTS[kind] if n not in ("mean", "median")]
    missing = [n for n in required if n not in numbers]
    if missing:
        raise ParameterError(f"{source}: {kind} needs {', '.join(missing)}")
    try:
        return DISTRIBUTIONS[kind](**numbers)
    except ParameterError as error:
        raise ParameterError(f"{source}: {error}") from None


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
    """PNG: per output, the linearized one-sigma swing sqrt(<(dy/dp_k)^2> var(p_k)) of
    each input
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
    for ax, name in zip(axes[:, 0], variables, strict=True):
        i = attribution.variables.index(name)
        swing = np.sqrt(attribution.mean_square_derivative[i] * attribution.parameter_variance)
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
        linearized = np.sqrt(attribution.linearized_variance[i])
        ax.set_title(
            f"{name} at {attribution.time:g} s: std {mc:.4g} {unit} (Monte Carlo, dashed), "
            f"{linearized:.4g} {unit} (linearized)",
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


def plot_footprint(path: str | os.PathLike, result, color_by: str | None = None) -> Path:
    """PNG: every usable realization's lateral position (Y, Z) at the last time slice,
    coloured by its draw of `color_by` (default the first dispersed parameter), with the
    sample mean and the 1-, 2- and 3-sigma ellipses of the sample covariance."""
    plt = pyplot()
    y = result.slices.states[-1, :, result.variable("Y_m")] / 1e3
    z = result.slices.states[-1, :, result.variable("Z_m")] / 1e3
    name = color_by or result.dispersed[0]
    values = result.draws[result.usable][:, result.dispersed.index(name)]
    fig, ax = plt.subplots(figsize=(6.5, 5.5))
    points = ax.scatter(y, z, c=values, s=6, cmap="viridis")
    fig.colorbar(points, ax=ax, label=f"{name} (draw)")
    mean = np.array([y.mean(), z.mean()])
    eigenvalues, eigenvectors = np.linalg.eigh(np.cov(y, z))
    angle = np.linspace(0.0, 2 * np.pi, 200)
    circle = np.stack([np.cos(angle), np.sin(angle)])
    for k in (1, 2, 3):
        ellipse = mean[:, None] + eigenvectors @ (
            k * np.sqrt(np.maximum(eigenvalues, 0))[:, None] * circle
        )
        ax.plot(*ellipse, color="black", lw=0.8, ls="-" if k == 1 else "--")
    ax.plot(*mean, "k+", ms=10)
    ax.set_xlabel("Y [km]")
    ax.set_ylabel("Z [km]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title(
        f"Lateral position at {result.slices.times[-1]:g} s, N = {y.size}: mean (+), 1, 2, 3 sigma",
        fontsize=9,
    )
    ax.grid(alpha=0.3)
    return save_figure(fig, path, dpi=110)
