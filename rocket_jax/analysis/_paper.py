"""Reproduce the paper's Sec. IV: the computations behind `rocket-jax paper`.

`compute_paper(...)` runs everything (no files); `io._paper.write_paper` turns the result into the
figures (`figures`), `summary.json` and `REPORT.md`.
"""

from __future__ import annotations

import dataclasses
import math
import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..core._errors import ParameterError
from ..core._progress import AbstractProgressMeter, NoProgressMeter
from ..ensemble._engine import run_ensemble
from ..ensemble._executor import AbstractExecutor
from ..ensemble._faults import FAULTS
from ..ensemble._options import DEFAULT_SLICE_TIMES, EnsembleOutput, Execution
from ..ensemble._realizations import MAX_SEED, check_seed
from ..ensemble._result import EnsembleResult
from ..integrate._flight import Trajectory, simulate
from ..integrate._grid import TimeGrid
from ..model._closure import load_scale, side_load_sigma
from ..model._dispersion import Dispersion
from ..model._gasdynamics import thrust
from ..model._params import RocketParams
from ..model._separation import engine_state, exit_altitude, separation_state
from ..model._sideload import SideLoadSpec, model_name
from ..model._spatial import Line, draw_loads
from ..model._temporal import OrnsteinUhlenbeck, PerStep
from ._stats import anderson_darling, crossing_time

T_FINAL = 25.0
DT_STUDY = (0.5e-3, 1e-3, 2e-3, 4e-3)
DT_STUDY_TIME = 11.0
ENSEMBLE_BLOCK_KEYS = {
    "Y_m": "y_m",
    "Z_m": "z_m",
    "vY_m_s": "vy_m_s",
    "vZ_m_s": "vz_m_s",
    "wx_rad_s": "wx_rad_s",
    "wy_rad_s": "wy_rad_s",
    "wz_rad_s": "wz_rad_s",
}
"""The state columns (`VARIABLES` names) of the `summary.json` ensemble block, and the
key of each there."""


@dataclasses.dataclass(frozen=True)
class DtStudyRow:
    """One run of the dt study: the step `dt` [s], the `std` of w_y at 11 s [rad/s] of the
    usable realizations, and those `left_out` for a numerical fault (`left_out`)."""

    dt: float
    std: float
    left_out: dict


@dataclasses.dataclass(frozen=True)
class SeparationProfile:
    """The mean separation line at altitudes from 0 to where the side loads end (arrays
    over `altitude_m` [m]): the `ambient_pressure_Pa`, the line's `radius_m` and
    `axial_position_m`, the pressures just upstream and downstream of it
    (`upstream_pressure_Pa`, `downstream_pressure_Pa`) and the per-component side-load
    standard deviation `sigma_N` of Eqs. 36 and 48."""

    altitude_m: np.ndarray
    ambient_pressure_Pa: np.ndarray
    radius_m: np.ndarray
    axial_position_m: np.ndarray
    upstream_pressure_Pa: np.ndarray
    downstream_pressure_Pa: np.ndarray
    sigma_N: np.ndarray


@dataclasses.dataclass(frozen=True)
class PressureProfile:
    """The ambient pressure `ambient_pressure_Pa` over `altitude_m` (0 to 30 km)."""

    altitude_m: np.ndarray
    ambient_pressure_Pa: np.ndarray


@dataclasses.dataclass(frozen=True)
class SeparationLine:
    """One random separation line (`Line`): the angles `phi` [rad] and displacements
    `s` [m] of its points, the mean `radius` [m] and `axial` position [m] (0-d arrays),
    and the side `force` (F_sy, F_sz) [N] it gives."""

    phi: np.ndarray
    s: np.ndarray
    radius: np.ndarray
    axial: np.ndarray
    force: np.ndarray


@dataclasses.dataclass(frozen=True)
class Reproduction:
    """Everything `rocket-jax paper` computes (NumPy arrays and floats).

    **Fields:** the `preset` name, the side-load models' names (`spatial_name`,
    `temporal_name`), the step `dt` [s] and the `params` (`RocketParams`); the
    `deterministic` flight and the `ensemble`; the `dt_study` (`{"per_step": rows,
    "ou": rows}`, each a tuple of `DtStudyRow`) and its `dt_study_n`; the
    `separation_profile` (`SeparationProfile`) and `pressure_profile`
    (`PressureProfile`); the isentropic `exit_pressure` [Pa], the `mass_flow` [kg/s]
    and the `thrust_sea_level` [N]; one random separation `line` (`SeparationLine`) and
    the side-load draws `loads` (n, 2) [N] at lift-off with their `sigma_liftoff` [N];
    when and where the side loads end (`side_load_end_time` [s], `None` if never;
    `side_load_end_altitude` [m]); the `wall_time` [s] and the `dispersion`.
    """

    preset: str
    spatial_name: str
    temporal_name: str
    dt: float
    params: RocketParams
    deterministic: Trajectory
    ensemble: EnsembleResult
    dt_study: dict[str, tuple[DtStudyRow, ...]]
    dt_study_n: int
    separation_profile: SeparationProfile
    pressure_profile: PressureProfile
    exit_pressure: float
    mass_flow: float
    thrust_sea_level: float
    line: SeparationLine
    loads: np.ndarray
    sigma_liftoff: float
    side_load_end_time: float | None
    side_load_end_altitude: float
    wall_time: float
    dispersion: Dispersion | None = None


def _save_every(dt: float) -> int:
    """Every 10 ms where dt divides it, else every step (a bad dt is left to `TimeGrid`)."""
    if not (isinstance(dt, int | float) and math.isfinite(dt) and dt > 0.0):
        return 1
    ratio = 0.01 / dt
    return round(ratio) if abs(ratio - round(ratio)) < 1e-9 and round(ratio) >= 1 else 1


class DtStudy(eqx.Module):
    """The dt study of `rocket-jax paper`: std of w_y at 11 s against the step, for the
    `per_step` and `ou` temporal models.

    **Fields:** `n`: realizations per run (default 200; at most the ensemble's n);
    `steps`: the steps dt [s] (default 0.5, 1, 2 and 4 ms).
    """

    n: int = 200
    steps: tuple[float, ...] = eqx.field(default=DT_STUDY, converter=lambda s: tuple(map(float, s)))


def _dt_study(
    params, spatial, n, seed, steps, progress: AbstractProgressMeter, execution, dispersion=None
):
    study = {}
    models = {"per_step": PerStep(), "ou": OrnsteinUhlenbeck()}
    for name, temporal in models.items():
        rows = []
        for dt in steps:
            meter = progress.labelled(f"dt study {name} dt={dt * 1e3:g} ms")
            result = run_ensemble(
                params,
                n,
                seed,
                grid=TimeGrid(dt, DT_STUDY_TIME, round(DT_STUDY_TIME / dt)),
                side_load=SideLoadSpec(spatial, temporal),
                output=EnsembleOutput(slice_times=(DT_STUDY_TIME,), keep=()),
                execution=execution,
                progress=meter,
                dispersion=dispersion,
            )
            std = float(result.moments.std[-1, result.variable("wy_rad_s")])
            rows.append(DtStudyRow(dt, std, left_out(result)))
        study[name] = tuple(rows)
    return study


def separation_profile(params, end_altitude: float) -> SeparationProfile:
    """The `SeparationProfile` at 60 altitudes from 0 to `end_altitude` [m]."""
    altitude = jnp.linspace(0.0, end_altitude, 60)
    pressure = params.atmosphere.pressure(altitude)
    states = jax.vmap(lambda p: separation_state(p, params))(pressure)
    profile = {
        "altitude_m": np.asarray(altitude),
        "ambient_pressure_Pa": np.asarray(pressure),
        "radius_m": np.asarray(states.radius),
        "axial_position_m": np.asarray(states.axial_position),
        "upstream_pressure_Pa": np.asarray(states.upstream_pressure),
        "downstream_pressure_Pa": np.asarray(states.downstream_pressure),
    }
    jump = profile["upstream_pressure_Pa"] - profile["ambient_pressure_Pa"]
    interaction_length = float(params.separation.interaction_length)
    profile["sigma_N"] = np.abs(load_scale(profile["radius_m"], jump, interaction_length))
    return SeparationProfile(**profile)


def pressure_profile(params) -> PressureProfile:
    """The `PressureProfile` at 301 altitudes from 0 to 30 km."""
    altitude = np.linspace(0.0, 30_000.0, 301)
    return PressureProfile(altitude, np.asarray(params.atmosphere.pressure(altitude)))


def separation_line(params, spatial: Line, key, ambient_pressure):
    """One random separation line for plots: (phi_j [rad], s_j [m], mean radius R [m],
    mean axial position x_s [m], force (F_sy, F_sz) [N])."""
    state = separation_state(ambient_pressure, params)
    xi = jax.random.normal(key, (spatial.inputs,))
    s = spatial.displacements(xi, params.separation.interaction_length)
    force = spatial.force(
        xi,
        state.radius,
        state.upstream_pressure - ambient_pressure,
        params.separation.interaction_length,
    )
    return spatial.angles, s, state.radius, state.axial_position, force


def compute_paper(
    params,
    preset: str = "paper",
    *,
    n: int = 1000,
    seed: int = 0,
    side_load: SideLoadSpec | None = None,
    dt: float = 1e-3,
    dt_study: DtStudy | None = None,
    load_draws: int = 100_000,
    progress: AbstractProgressMeter | None = None,
    executor: AbstractExecutor | None = None,
    dispersion: Dispersion | None = None,
) -> Reproduction:
    """Run the deterministic flight, the ensemble, the dt study and the side-load draws.

    **Arguments:** `params` and the name of its `preset`; `n` realizations from `seed`
    with `side_load` (a `SideLoadSpec`, default `Direct()` x `PerStep()`); step `dt` [s];
    `dt_study` (a `DtStudy`) flies its realizations to 11 s for each of its steps with
    `per_step` and `ou`; `load_draws` side loads at lift-off feed the amplitude
    histogram; `progress` is an `AbstractProgressMeter` (default none), its bars labelled
    per run; `executor` runs the ensembles' blocks (default the local devices, e.g. a
    `DaskExecutor`; results are the same); `dispersion` (a `Dispersion`, default none)
    disperses the parameters of every ensemble (the ensemble and the dt study; the
    deterministic flight and the side-load draws stay nominal).
    """
    start = time.perf_counter()
    if check_seed(seed) == MAX_SEED:  # the amplitude histogram draws from PRNGKey(seed + 1)
        raise ParameterError(f"seed = {seed} is not allowed: it must be at most 2**63 - 2")
    side_load = SideLoadSpec() if side_load is None else side_load
    dt_study = DtStudy() if dt_study is None else dt_study
    progress = NoProgressMeter() if progress is None else progress
    spatial = side_load.spatial
    save_every = _save_every(dt)
    grid = TimeGrid(dt, T_FINAL, save_every)
    deterministic = jax.device_get(simulate(params, grid))
    execution = Execution(executor=executor)
    ensemble = run_ensemble(
        params,
        n,
        seed,
        grid=grid,
        side_load=side_load,
        output=EnsembleOutput(slice_times=DEFAULT_SLICE_TIMES, keep=tuple(range(min(100, n)))),
        execution=execution,
        progress=progress,
        dispersion=dispersion,
    )
    study_n = max(2, min(n, dt_study.n))
    dt_rows = _dt_study(
        params, spatial, study_n, seed, dt_study.steps, progress, execution, dispersion=dispersion
    )
    return _reproduction(
        params,
        preset,
        side_load,
        dt,
        flights=(deterministic, ensemble, dt_rows, study_n),
        seed=seed,
        load_draws=load_draws,
        start=start,
        dispersion=dispersion,
    )


def _reproduction(
    params, preset, side_load, dt, flights, seed, load_draws, start, dispersion
) -> Reproduction:
    """The `Reproduction` of the `flights` (the deterministic flight, the ensemble, the
    dt study's rows and its N), with the nozzle, separation and side-load figures that
    need no flight: the pressure and separation profiles, one random separation line
    (`PRNGKey(seed)`) and `load_draws` side loads at lift-off (`PRNGKey(seed + 1)`)."""
    deterministic, ensemble, dt_rows, study_n = flights
    spatial = side_load.spatial
    end_altitude = float(exit_altitude(params))
    sea_level = float(params.atmosphere.pressure(0.0))
    line = separation_line(params, Line(64), jax.random.PRNGKey(seed), sea_level)
    loads = draw_loads(params, spatial, jax.random.PRNGKey(seed + 1), load_draws, sea_level)
    altitude = np.asarray(deterministic.state.position[:, 0])
    nozzle_exit = engine_state(params)
    return Reproduction(
        preset=preset,
        spatial_name=model_name(side_load.spatial),
        temporal_name=model_name(side_load.temporal),
        dt=dt,
        params=params,
        deterministic=deterministic,
        ensemble=ensemble,
        dt_study=dt_rows,
        dt_study_n=study_n,
        separation_profile=separation_profile(params, end_altitude),
        pressure_profile=pressure_profile(params),
        exit_pressure=float(nozzle_exit.pressure),
        mass_flow=float(nozzle_exit.mass_flow),
        thrust_sea_level=float(thrust(nozzle_exit, params.atmosphere.pressure(0.0))),
        line=SeparationLine(*map(np.asarray, line)),
        loads=np.asarray(loads),
        sigma_liftoff=float(side_load_sigma(sea_level, params)),
        side_load_end_time=crossing_time(np.asarray(deterministic.t), altitude, end_altitude),
        side_load_end_altitude=end_altitude,
        wall_time=time.perf_counter() - start,
        dispersion=dispersion,
    )


@dataclasses.dataclass(frozen=True)
class SliceStatistics:
    """One state column of an ensemble at its time slices: `mean` and `std` (ddof 1) of
    the usable samples (S,), and their Anderson-Darling normality tests (one per slice)."""

    mean: np.ndarray
    std: np.ndarray
    normality: list


def slice_statistics(result: EnsembleResult, name: str) -> SliceStatistics:
    """The `SliceStatistics` of column `name` (a `VARIABLES` name) of `result`."""
    samples = result.slices.states[:, :, result.variable(name)]
    return SliceStatistics(
        mean=samples.mean(axis=1),
        std=samples.std(axis=1, ddof=1),
        normality=[anderson_darling(samples[k]) for k in range(len(result.slices.times))],
    )


def left_out(result: EnsembleResult) -> dict:
    """The realizations of an ensemble left out of its statistics for a numerical fault:
    `n_used`, `n_left_out`, `left_out` ({fault kind: count}, every kind of `FAULTS`; a
    realization can have several), `left_out_indices` and `first_left_out_time_s` (the
    earliest first saved time of a fault; None if none)."""
    return {
        "n_used": int(result.n - result.n_faulty),
        "n_left_out": result.n_faulty,
        "left_out": {
            kind: int(np.asarray(result.faults.kinds)[:, k].sum()) for k, kind in enumerate(FAULTS)
        },
        "left_out_indices": [int(i) for i in result.faults.indices],
        "first_left_out_time_s": float(np.min(result.faults.times)) if result.n_faulty else None,
    }
