"""Files of `rocket-jax design control`: `control_tuning.json`, `tuned.toml` (the
parameters with the tuned gains, a config file for the other commands) and
`convergence.png`; and of `design authority`: `authority.json`, `authority.png`."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from ..core._atomic import atomic_write
from ..design._authority import AuthorityPoint, AuthoritySweep
from ..design._evaluation import TERMS, Evaluation
from ..design._tuning import GridScan, HoldOut, Tuning
from ..model._params import RocketParams
from ._config import dump
from ._files import pyplot, save_figure, write_json
from ._json import json_float


def evaluation_as_dict(evaluation: Evaluation, fields) -> dict:
    """One iterate of `control_tuning.json`: values, J and its terms with standard
    errors, the gradient (when computed) and the diverged realizations."""
    data = {
        "values": dict(zip(fields, evaluation.values.tolist(), strict=True)),
        "objective": json_float(evaluation.objective),
        "objective_stderr": json_float(evaluation.objective_stderr),
        "terms": {k: json_float(v) for k, v in zip(TERMS, evaluation.terms, strict=True)},
        "terms_stderr": {
            k: json_float(v) for k, v in zip(TERMS, evaluation.terms_stderr, strict=True)
        },
        "unstable": [{"realization": int(i), "time_s": float(t)} for i, t in evaluation.unstable],
    }
    if evaluation.gradient is not None:
        gradient = map(json_float, evaluation.gradient)
        data["gradient_d_log"] = dict(zip(fields, gradient, strict=True))
        stderr = map(json_float, evaluation.gradient_stderr)
        data["gradient_d_log_stderr"] = dict(zip(fields, stderr, strict=True))
    if evaluation.penalty is not None:
        data["penalty"] = json_float(evaluation.penalty)
    return data


def tuning_as_dict(tuning: Tuning) -> dict:
    """The tuning's part of `control_tuning.json`."""
    fields = tuning.fields
    return {
        "fields": list(fields),
        "objective": tuning.objective.describe(),
        "weights": dict(zip(TERMS, tuning.objective.weights().tolist(), strict=True)),
        **_penalty_entry(tuning.objective.penalty),
        "keys": tuning.keys,
        "mode": tuning.mode,
        "stop_reason": tuning.stop_reason,
        "result_iterate": tuning.result,
        "result": evaluation_as_dict(tuning.best, fields),
        "start": evaluation_as_dict(tuning.iterates[0], fields),
        "iterates": [evaluation_as_dict(e, fields) for e in tuning.iterates],
    }


def _penalty_entry(penalty) -> dict:
    """`control_tuning.json`'s `penalty` entry: the penalty's fields (none without one)."""
    if penalty is None:
        return {}
    return {"penalty": {"kind": type(penalty).__name__, **dataclasses.asdict(penalty)}}


def grid_scan_as_dict(grid: GridScan) -> dict:
    """The `grid_scan` of `control_tuning.json`."""
    values, best = grid.best()
    return {
        "fields": list(grid.fields),
        "axes": [a.tolist() for a in grid.axes],
        "objective": [json_float(v) for v in grid.objective.ravel()],
        "objective_stderr": [json_float(v) for v in grid.objective_stderr.ravel()],
        "unstable": grid.unstable.ravel().tolist(),
        "best_values": dict(zip(grid.fields, values, strict=True)),
        "best_objective": json_float(best),
    }


def authority_point_as_dict(point: AuthorityPoint) -> dict:
    """One point of `authority.json`: every field, the diverged realizations as records."""
    data = dataclasses.asdict(point)
    data["gimbal_needed_interval"] = list(point.gimbal_needed_interval)
    data["unstable"] = [{"realization": i, "time_s": t} for i, t in point.unstable]
    return data


def authority_sweep_as_dict(sweep: AuthoritySweep) -> dict:
    """The sweep's part of `authority.json`."""
    return {
        "points": [authority_point_as_dict(p) for p in sweep.points],
        "front_area_ratios": [sweep.points[i].area_ratio for i in sweep.front],
    }


def _iterate_arrays(tuning: Tuning):
    """(objective, its SE, field values (k, P), gradient (k, P), its SE) per iterate."""
    its = tuning.iterates
    objective = np.array([e.objective for e in its])
    objective_se = np.array([e.objective_stderr for e in its])
    values = np.array([e.values for e in its])
    gradient = np.array([e.gradient for e in its], dtype=float)
    gradient_se = np.array([e.gradient_stderr for e in its], dtype=float)
    return objective, objective_se, values, gradient, gradient_se


def plot_convergence(path, tuning: Tuning, grid: GridScan | None = None, title: str = "") -> Path:
    """J +- 1 SE per iterate; |dJ/d ln value| per field against its 2-SE noise level; and
    the path of the first two fields, over the grid scan's J when there is one."""
    plt = pyplot()
    objective, objective_se, values, gradient, gradient_se = _iterate_arrays(tuning)
    iterations = np.arange(objective.size)
    fig, (ax_j, ax_g, ax_p) = plt.subplots(1, 3, figsize=(14, 4))
    ax_j.errorbar(iterations, objective, yerr=objective_se, fmt="o-", ms=3, capsize=2)
    ax_j.plot(tuning.result, tuning.best.objective, "*", ms=14, color="C3", mec="k", label="result")
    ax_j.set_xlabel("iterate")
    ax_j.set_ylabel(f"J = {tuning.objective.describe()}")
    ax_j.legend(fontsize=8)
    ax_j.grid(alpha=0.3)
    for j, name in enumerate(tuning.fields):
        ax_g.semilogy(
            iterations,
            np.abs(gradient[:, j]) + 1e-300,
            "o-",
            ms=3,
            color=f"C{j}",
            label=f"|dJ/d ln {name}|",
        )
        ax_g.semilogy(iterations, 2.0 * gradient_se[:, j], ":", color=f"C{j}", label="2 SE")
    ax_g.set_xlabel("iterate")
    ax_g.legend(fontsize=7)
    ax_g.grid(alpha=0.3, which="both")
    _plot_path(ax_p, fig, tuning, values, grid)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return save_figure(fig, path)


def _plot_path(ax, fig, tuning: Tuning, values, grid: GridScan | None) -> None:
    from matplotlib import colors, ticker

    if values.shape[1] == 1:
        ax.plot(np.arange(values.shape[0]), values[:, 0], "o-", ms=3)
        ax.set_xlabel("iterate")
        ax.set_ylabel(tuning.fields[0])
        ax.grid(alpha=0.3)
        return
    if grid is not None and len(grid.fields) == 2 and grid.fields == tuning.fields[:2]:
        x, y = np.meshgrid(grid.axes[0], grid.axes[1], indexing="ij")
        surface = np.where(grid.unstable == 0, grid.objective, np.nan)
        finite = surface[np.isfinite(surface) & (surface > 0)]
        levels = np.geomspace(finite.min(), finite.max(), 20) if finite.size > 1 else 20
        norm = colors.LogNorm() if finite.size > 1 else None
        filled = ax.contourf(x, y, surface, levels=levels, cmap="viridis", norm=norm)
        bar = fig.colorbar(filled, ax=ax, label="J (grid scan, same keys; blank: diverged)")
        bar.ax.yaxis.set_major_formatter(ticker.FormatStrFormatter("%.3g"))
        bar.ax.yaxis.set_minor_formatter(ticker.NullFormatter())
        best, _ = grid.best()
        ax.plot(*best, "s", ms=9, mfc="none", mec="w", mew=2, label="best grid point")
    ax.plot(values[:, 0], values[:, 1], "o-", ms=3, color="C1", label="Adam iterates")
    ax.plot(*tuning.best.values[:2], "*", ms=14, color="C3", mec="k", label="result")
    ax.set_xscale("log")
    ax.set_yscale("log")
    for axis in (ax.xaxis, ax.yaxis):
        axis.set_major_locator(ticker.LogLocator(subs=(1.0, 2.0, 5.0)))
        axis.set_major_formatter(ticker.FormatStrFormatter("%g"))
        axis.set_minor_formatter(ticker.NullFormatter())
    ax.set_xlabel(tuning.fields[0])
    ax.set_ylabel(tuning.fields[1])
    ax.legend(fontsize=7)


def no_worse(tuning: Tuning, grid: GridScan) -> bool:
    """Whether the result's J is no worse than the best grid point's, to 1e-9 relative:
    the grid's values come from the values-only program, whose last bits differ from
    those of the gradient program at the same point."""
    best = grid.best()[1]
    return bool(tuning.best.objective <= best + 1e-9 * abs(best))


def write_tuning(
    out,
    tuning: Tuning,
    params: RocketParams,
    summary: dict,
    grid: GridScan | None = None,
    holdout: HoldOut | None = None,
) -> list[Path]:
    """Write `control_tuning.json` (`summary`, the iterates, the result, the grid scan,
    the hold-out evaluation), `tuned.toml` (`params` with the result's values) and
    `convergence.png` into `out`."""
    out = Path(out)
    data = {**summary, "term_definitions": TERMS, **tuning_as_dict(tuning)}
    if holdout is not None:
        data["holdout"] = {
            "seed": holdout.seed,
            "n": holdout.result.n,
            "start": evaluation_as_dict(holdout.start, tuning.fields),
            "result": evaluation_as_dict(holdout.result, tuning.fields),
        }
    if grid is not None:
        data["grid_scan"] = grid_scan_as_dict(grid)
        data["grid_check"] = {
            "result_objective": tuning.best.objective,
            "best_grid_objective": grid.best()[1],
            "result_no_worse": no_worse(tuning, grid),
        }
    tuned = tuning.params(params)
    heading = (
        "# The parameters with the gains of `rocket-jax design control`\n"
        f"# ({tuning.objective.describe()}; {summary.get('title', '')})\n"
    )
    toml = out / "tuned.toml"
    atomic_write(toml, lambda tmp: tmp.write_text(heading + dump(tuned)))
    return [
        write_json(out / "control_tuning.json", data),
        toml,
        plot_convergence(out / "convergence.png", tuning, grid, summary.get("title", "")),
    ]


def plot_authority(path, sweep: AuthoritySweep, time: float, title: str = "") -> Path:
    """Left: the mean altitude and the gimbal angle needed against eps, with error bars
    and AD tangents. Right: altitude against the angle needed, the front joined."""
    plt = pyplot()
    points = sweep.points
    eps = np.array([p.area_ratio for p in points])
    altitude = np.array([p.mean_altitude for p in points])
    altitude_se = np.array([p.mean_altitude_stderr for p in points])
    needed = np.array([p.gimbal_needed for p in points])
    low = np.array(
        [
            np.nan if p.gimbal_needed_interval[0] is None else p.gimbal_needed_interval[0]
            for p in points
        ]
    )
    high = np.array(
        [
            np.nan if p.gimbal_needed_interval[1] is None else p.gimbal_needed_interval[1]
            for p in points
        ]
    )
    # an interval from order statistics may lie wholly above the interpolated quantile
    # (few realizations, a high quantile): its bar then starts at the value
    bars = np.maximum(
        np.vstack(
            [
                needed - np.where(np.isnan(low), needed, low),
                np.where(np.isnan(high), needed, high) - needed,
            ]
        ),
        0.0,
    )
    quantile = points[0].quantile
    fig, (ax_alt, ax_front) = plt.subplots(1, 2, figsize=(12, 4.5))
    ax_angle = ax_alt.twinx()
    ax_alt.errorbar(eps, altitude, yerr=altitude_se, fmt="o", color="C0", ms=4, capsize=2)
    ax_angle.errorbar(eps, needed, yerr=bars, fmt="s", color="C3", ms=4, capsize=2)
    half = 0.3 * (np.min(np.diff(np.sort(eps))) if eps.size > 1 else 1.0)
    for p in points:
        e = p.area_ratio
        ax_alt.plot(
            [e - half, e + half],
            p.mean_altitude + p.mean_altitude_derivative * np.array([-half, half]),
            color="C0",
            lw=1.2,
        )
        ax_angle.plot(
            [e - half, e + half],
            p.gimbal_needed + p.gimbal_needed_derivative * np.array([-half, half]),
            color="C3",
            lw=1.2,
        )
    ax_alt.set_xlabel("exit area ratio A_e/A_t")
    ax_alt.set_ylabel(f"mean altitude at {time:g} s [m] (±1 SE)", color="C0")
    ax_angle.set_ylabel(
        f"angle needed, P(sat) <= {100 * (1 - quantile):.2g} % [deg] (95 % interval)", color="C3"
    )
    ax_alt.set_title("points with error bars; lines: AD tangents d/d eps", fontsize=9)
    ax_alt.grid(alpha=0.3)
    front = sweep.front
    ax_front.errorbar(needed, altitude, xerr=bars, yerr=altitude_se, fmt="none", ecolor="0.6")
    dots = ax_front.scatter(needed, altitude, c=eps, cmap="viridis", zorder=3)
    fig.colorbar(dots, ax=ax_front, label="exit area ratio")
    ordered = sorted(front, key=lambda i: needed[i])
    ax_front.plot(
        needed[ordered], altitude[ordered], "-o", color="C1", mfc="none", ms=12, label="front"
    )
    ax_front.set_xlabel("gimbal angle needed [deg]")
    ax_front.set_ylabel(f"mean altitude at {time:g} s [m]")
    ax_front.legend(fontsize=8)
    ax_front.grid(alpha=0.3)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return save_figure(fig, path)


def write_authority(out, sweep: AuthoritySweep, summary: dict, time: float) -> list[Path]:
    """Write `authority.json` (`summary` and the sweep) and `authority.png` into `out`."""
    out = Path(out)
    return [
        write_json(out / "authority.json", {**summary, **authority_sweep_as_dict(sweep)}),
        plot_authority(out / "authority.png", sweep, time, summary.get("title", "")),
    ]
