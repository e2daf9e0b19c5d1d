"""Files of design studies: the sensitivity table (markdown and JSON), and the area-ratio
study's `area_ratio_study.json` and its three plots; the configuration keys every design
study's JSON starts with (`design_configuration`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .._version import __version__
from ..design._area_ratio import AreaRatioStudy, Optimisation, Sweep, tradeoff
from ..design._objectives import OBJECTIVES, Sensitivity
from ._files import pyplot, save_figure, write_json
from ._json import json_floats
from ._run_options import ParameterChoice, SideLoadOptions


def design_configuration(
    choice: ParameterChoice, n: int, seed: int, side_load: SideLoadOptions, dt: float, t: float
) -> dict:
    """The keys every design study's JSON starts with: the version, where the parameters
    came from, the realizations, the side-load models, the step `dt` [s], the time T
    `t` [s] and the gate width."""
    return {
        "package_version": __version__,
        "preset": choice.preset,
        "thrust_model": choice.thrust_model,
        "overrides": list(choice.overrides),
        "n": n,
        "seed": seed,
        "spatial": side_load.spatial,
        "temporal": side_load.temporal,
        "dt_s": dt,
        "time_s": t,
        "gate_width": side_load.gate_width,
    }


_LABELS = {
    "mean_altitude": "mean altitude [m]",
    "mean_speed": "mean speed [m/s]",
    "rms_lateral": "RMS lateral displacement [m]",
    "rms_rate": "RMS pitch/yaw rate [rad/s]",
    "side_load_impulse": "side-load impulse [N s]",
}


def sensitivity_table(result: Sensitivity) -> str:
    """A markdown table of the elasticities: one row per parameter, one column per
    objective."""
    head = "| parameter | value | " + " | ".join(result.objectives) + " |"
    rule = "| --- | --- | " + " | ".join("---" for _ in result.objectives) + " |"
    rows = [head, rule]
    for j, name in enumerate(result.parameters):
        cells = " | ".join(f"{e:.4g}" for e in result.elasticities[:, j])
        rows.append(f"| {name} | {result.values[j]:.6g} | {cells} |")
    return "\n".join(rows)


def sensitivity_as_dict(result: Sensitivity) -> dict:
    """The sensitivity table as JSON: parameter values, and per objective its value,
    gradient and elasticities (null where undefined)."""
    return {
        "parameters": list(result.parameters),
        "parameter_values": result.values.tolist(),
        "objectives": {
            name: {
                "value": float(result.objective_values[i]),
                "gradient": dict(zip(result.parameters, result.gradients[i].tolist(), strict=True)),
                "elasticity": dict(
                    zip(result.parameters, json_floats(result.elasticities[i]), strict=True)
                ),
            }
            for i, name in enumerate(result.objectives)
        },
    }


def plot_sweep(path, result: Sweep, time: float, title: str = "") -> Path:
    """Each objective vs eps, the AD derivative drawn as a tangent at every point."""
    plt = pyplot()

    fig, axes = plt.subplots(1, len(OBJECTIVES), figsize=(4.0 * len(OBJECTIVES), 3.6))
    eps = result.area_ratio
    half = 0.35 * (np.min(np.diff(eps)) if eps.size > 1 else 1.0)
    for ax, name in zip(axes, OBJECTIVES, strict=True):
        ax.plot(eps, result.values[name], "o", color="C0", ms=4, label="ensemble value")
        for e, v, d in zip(eps, result.values[name], result.derivatives[name], strict=True):
            ax.plot([e - half, e + half], [v - d * half, v + d * half], color="C3", lw=1.5)
        ax.plot([], [], color="C3", label="AD tangent")
        ax.set_xlabel("exit area ratio A_e/A_t")
        ax.set_title(f"{_LABELS[name]} at {time:g} s", fontsize=9)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return save_figure(fig, path)


def plot_optimisation(path, result: AreaRatioStudy, title: str = "") -> Path:
    """J_lambda over the sweep with the optax iterate path, and |gradient| per iterate."""
    plt = pyplot()

    fig, (ax, ax_grad) = plt.subplots(1, 2, figsize=(11, 4))
    for k, opt in enumerate(result.optimisations):
        color = f"C{k}"
        swept = tradeoff(result.sweep.values, opt.lam)
        ax.plot(result.sweep.area_ratio, swept, "-", color=color, alpha=0.5)
        ax.plot(
            opt.area_ratio, opt.objective, ".", color=color, ms=5, label=f"lambda = {opt.lam:g}"
        )
        ax.plot(opt.optimum, opt.objective[-1], "*", color=color, ms=14, mec="k")
        ax_grad.semilogy(np.abs(opt.gradient) + 1e-300, "-o", color=color, ms=3)
    ax.set_xlabel("exit area ratio A_e/A_t")
    ax.set_ylabel("J = mean altitude - lambda RMS lateral [m]")
    ax.set_title("sweep (lines) and Adam iterates (dots); star: optimum", fontsize=9)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    ax_grad.set_xlabel("iteration")
    ax_grad.set_ylabel("|dJ / d ln eps| [m]")
    ax_grad.grid(alpha=0.3, which="both")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return save_figure(fig, path)


def plot_pareto(path, result: AreaRatioStudy, title: str = "") -> Path:
    """Mean altitude vs RMS lateral over the sweep, with each lambda's optimum."""
    plt = pyplot()

    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    values = result.sweep.values
    points = ax.scatter(
        values["rms_lateral"], values["mean_altitude"], c=result.sweep.area_ratio, cmap="viridis"
    )
    fig.colorbar(points, ax=ax, label="exit area ratio")
    for k, opt in enumerate(result.optimisations):
        ax.plot(
            opt.values["rms_lateral"],
            opt.values["mean_altitude"],
            "*",
            ms=15,
            color=f"C{k}",
            mec="k",
            label=f"optimum, lambda = {opt.lam:g}: eps = {opt.optimum:.2f}",
        )
    ax.set_xlabel("RMS lateral displacement [m]")
    ax.set_ylabel("mean altitude [m]")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    return save_figure(fig, path)


def write_area_ratio_study(out, result: AreaRatioStudy, summary: dict, time: float) -> list[Path]:
    """Write `area_ratio_study.json` (sweep, iterate paths, optima, `summary`) and the
    three plots into folder `out`."""
    out = Path(out)
    title = summary.get("title", "")
    data = {**summary, **area_ratio_study_as_dict(result)}
    return [
        write_json(out / "area_ratio_study.json", data),
        plot_sweep(out / "sweep.png", result.sweep, time, title),
        plot_optimisation(out / "optimisation.png", result, title),
        plot_pareto(out / "pareto.png", result, title),
    ]


def sweep_as_dict(sweep: Sweep) -> dict:
    """The `sweep` of `area_ratio_study.json`."""
    return {
        "area_ratio": sweep.area_ratio.tolist(),
        "values": {k: v.tolist() for k, v in sweep.values.items()},
        "derivatives_d_area_ratio": {k: v.tolist() for k, v in sweep.derivatives.items()},
    }


def optimisation_as_dict(optimisation: Optimisation) -> dict:
    """One of the `optimisations` of `area_ratio_study.json`."""
    return {
        "lambda": optimisation.lam,
        "optimum_area_ratio": optimisation.optimum,
        "objective_at_optimum_m": float(optimisation.objective[-1]),
        "gradient_at_optimum_m": float(optimisation.gradient[-1]),
        "values_at_optimum": optimisation.values,
        "path": {
            "area_ratio": optimisation.area_ratio.tolist(),
            "objective_m": optimisation.objective.tolist(),
            "gradient_m": optimisation.gradient.tolist(),
        },
    }


def area_ratio_study_as_dict(result: AreaRatioStudy) -> dict:
    """The study's part of `area_ratio_study.json`: sweep, optimisations and front."""
    return {
        "sweep": sweep_as_dict(result.sweep),
        "optimisations": [optimisation_as_dict(o) for o in result.optimisations],
        "pareto": [
            {
                "lambda": o.lam,
                "optimum_area_ratio": o.optimum,
                "sweep_best_area_ratio": result.sweep.best(o.lam),
                "mean_altitude_m": o.values["mean_altitude"],
                "rms_lateral_m": o.values["rms_lateral"],
            }
            for o in result.optimisations
        ],
    }
