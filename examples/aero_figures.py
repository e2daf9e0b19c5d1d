"""The figures and numbers of docs/aerodynamics.md.

    python examples/aero_figures.py [--n 1000] [--out docs/figures]

Writes `aero_margin.png` (static margin and C_N_alpha against Mach for the finned example
and the bare body with its nose), `aero_divergence.png` (the bare body's departure from
the vertical against the finned vehicle's, deterministic flights from a 1 mrad/s pitch
rate), `aero_ensemble.png` (std of the lateral position Y and of the pitch rate w_y against
time: the paper's vehicle, the finned one in still air and in the example's 5 m/s wind;
N realizations each, seed 0, the paper's per-step side loads, dt = 1 ms, 25 s) and prints
the numbers the page quotes as one JSON object.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import jax
import numpy as np

import rocket_jax as rj
from rocket_jax.io._files import pyplot
from rocket_jax.model._dynamics import rotation_matrix

HERE = Path(__file__).resolve().parent


def vehicles():
    finned = rj.load_params(HERE / "finned.toml")
    still = dataclasses.replace(finned, wind=None)
    bare = dataclasses.replace(still, aero=dataclasses.replace(still.aero, fin_count=0))
    return finned, still, bare


def margin_figure(still, bare, path: Path) -> dict:
    mach = np.linspace(0.0, 9.0, 181)
    plt = pyplot()
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    numbers = {}
    for label, params in (("finned (examples/finned.toml)", still), ("bare body + nose", bare)):
        margin = np.array([float(rj.static_margin(params, m)) for m in mach])
        slope = np.array([float(params.aero.coefficients(m, params.vehicle)[0]) for m in mach])
        top.plot(mach, margin, label=label)
        bottom.plot(mach, slope, label=label)
        numbers[label] = {"margin_M0_cal": margin[0], "margin_M9_cal": margin[-1]}
    top.axhline(0.0, color="k", lw=0.8)
    top.set_ylabel("static margin [calibers]")
    top.legend()
    bottom.set_ylabel("C_N_alpha [1/rad]")
    bottom.set_xlabel("Mach number")
    fig.suptitle("Barrowman coefficients; the centre of mass stays at b = 5 m")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return numbers


def tilt(trajectory) -> np.ndarray:
    axis = jax.vmap(lambda e: rotation_matrix(e)[0])(trajectory.state.euler)
    return np.degrees(np.arccos(np.clip(np.asarray(axis[:, 0]), -1.0, 1.0)))


def divergence_figure(still, bare, path: Path) -> dict:
    grid = rj.TimeGrid(dt=1e-3, t_final=8.0, save_every=10)
    nudged = rj.State(*(np.zeros(3),) * 3, omega=np.array([0.0, 1e-3, 0.0]))
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4))
    numbers = {}
    for label, params in (("bare body + nose", bare), ("finned", still)):
        trajectory = rj.simulate(params, grid, initial_state=nudged)
        angle = tilt(trajectory)
        t = np.asarray(trajectory.t)
        ax.semilogy(t, np.maximum(angle, 1e-6), label=label)
        beyond = np.flatnonzero(angle > 10.0)
        numbers[label] = {
            "tilt_at_8s_deg": float(angle[-1]),
            "time_to_10deg_s": float(t[beyond[0]]) if beyond.size else None,
        }
    ax.axhline(10.0, color="k", lw=0.8, ls=":")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("axis tilt from the vertical [deg]")
    ax.set_title("Deterministic flights from a 1 mrad/s pitch rate at lift-off, no side load")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return numbers


def ensemble_figure(paper, still, finned, n: int, path: Path) -> dict:
    grid = rj.TimeGrid()  # dt = 1 ms, 25 s, every 10th step saved
    output = rj.EnsembleOutput(slice_times=(7.0, 11.0, 25.0), keep=())
    runs = {
        "paper (axial drag only)": paper,
        "finned, still air": still,
        "finned, 5 m/s wind": finned,
    }
    plt = pyplot()
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(7, 7), sharex=True)
    numbers = {}
    y, wy = rj.VARIABLES.index("Y_m"), rj.VARIABLES.index("wy_rad_s")
    for label, params in runs.items():
        result = rj.run_ensemble(params, n, 0, grid=grid, output=output)
        top.semilogy(result.t[1:], result.std[1:, y], label=label)
        bottom.semilogy(result.t[1:], result.std[1:, wy], label=label)
        numbers[label] = {
            "n": result.n,
            "faulty": result.n_faulty,
            "std_Y_m_at_7_11_25s": result.std[[700, 1100, 2500], y].tolist(),
            "stderr_std_Y_m": result.std_stderr[[700, 1100, 2500], y].tolist(),
            "mean_Z_m_at_25s": float(result.mean[2500, 2]),
            "std_wy_rad_s_at_7_11_25s": result.std[[700, 1100, 2500], wy].tolist(),
            "stderr_std_wy": result.std_stderr[[700, 1100, 2500], wy].tolist(),
        }
    top.set_ylabel("std Y [m]")
    bottom.set_ylabel("std w_y [rad/s]")
    bottom.set_xlabel("t [s]")
    top.legend()
    fig.suptitle(f"Side-load ensembles, N = {n} each, seed 0, per-step loads, dt = 1 ms")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return numbers


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=1000)
    parser.add_argument("--out", type=Path, default=HERE.parent / "docs" / "figures")
    args = parser.parse_args()
    rj.use_all_cores()
    finned, still, bare = vehicles()
    args.out.mkdir(parents=True, exist_ok=True)
    numbers = {
        "margin": margin_figure(still, bare, args.out / "aero_margin.png"),
        "divergence": divergence_figure(still, bare, args.out / "aero_divergence.png"),
        "ensemble": ensemble_figure(
            rj.presets.paper(), still, finned, args.n, args.out / "aero_ensemble.png"
        ),
    }
    print(json.dumps(numbers, indent=1, default=float))


if __name__ == "__main__":
    main()
