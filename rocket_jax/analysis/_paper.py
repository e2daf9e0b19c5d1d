"""Reproduce the paper's Sec. IV: the computations behind `rocket-jax paper`.

`compute(...)` runs everything (no files); `write(...)` turns the result into the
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

from .._version import __version__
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
from ..model import _sideload as sideload
from ..model._dispersion import Dispersion
from ..model._gasdynamics import thrust
from ..model._separation import engine_state, exit_altitude, separation_state
from ..model._sideload import SideLoadSpec
from ._stats import anderson_darling, crossing_time

T_FINAL = 25.0
DT_STUDY = (0.5e-3, 1e-3, 2e-3, 4e-3)
DT_STUDY_TIME = 11.0
SUMMARY_VARIABLES = {
    "y_m": "Y_m",
    "z_m": "Z_m",
    "vy_m_s": "vY_m_s",
    "vz_m_s": "vZ_m_s",
    "wx_rad_s": "wx_rad_s",
    "wy_rad_s": "wy_rad_s",
    "wz_rad_s": "wz_rad_s",
}


@dataclasses.dataclass
class Reproduction:
    """Everything `rocket-jax paper` computes (NumPy arrays and floats)."""

    preset: str
    spatial_name: str
    temporal_name: str
    dt: float
    params: object
    deterministic: Trajectory
    ensemble: EnsembleResult
    dt_study: dict  # {"per_step": [(dt, std, left_out)], "ou": [...]}; left_out: `left_out`
    dt_study_n: int
    separation_profile: dict  # altitude -> arrays
    line: dict  # one random separation line at lift-off
    loads: np.ndarray  # (n, 2) side-load draws at lift-off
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
    models = {"per_step": sideload.PerStep(), "ou": sideload.OrnsteinUhlenbeck()}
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
            rows.append((dt, float(result.std[-1, result.variable("wy_rad_s")]), left_out(result)))
        study[name] = rows
    return study


def _separation_profile(params, end_altitude: float) -> dict:
    altitude = jnp.linspace(0.0, end_altitude, 60)
    pressure = params.atmosphere.pressure(altitude)
    states = jax.vmap(lambda p: separation_state(p, params))(pressure)
    return {
        "altitude_m": np.asarray(altitude),
        "ambient_pressure_Pa": np.asarray(pressure),
        "radius_m": np.asarray(states.radius),
        "axial_position_m": np.asarray(states.axial_position),
        "upstream_pressure_Pa": np.asarray(states.upstream_pressure),
        "downstream_pressure_Pa": np.asarray(states.downstream_pressure),
    }


def compute(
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
    end_altitude = float(exit_altitude(params))
    sea_level = float(params.atmosphere.pressure(0.0))
    line = sideload.separation_line(params, sideload.Line(64), jax.random.PRNGKey(seed), sea_level)
    loads = sideload.draw_loads(
        params, spatial, jax.random.PRNGKey(seed + 1), load_draws, sea_level
    )
    altitude = np.asarray(deterministic.state.position[:, 0])
    return Reproduction(
        preset=preset,
        spatial_name=sideload.model_name(side_load.spatial),
        temporal_name=sideload.model_name(side_load.temporal),
        dt=dt,
        params=params,
        deterministic=deterministic,
        ensemble=ensemble,
        dt_study=dt_rows,
        dt_study_n=study_n,
        separation_profile=_separation_profile(params, end_altitude),
        line=dict(
            zip(("phi", "s", "radius", "axial", "force"), map(np.asarray, line), strict=True)
        ),
        loads=np.asarray(loads),
        sigma_liftoff=float(sideload.sigma_exact(sea_level, params)),
        side_load_end_time=crossing_time(np.asarray(deterministic.t), altitude, end_altitude),
        side_load_end_altitude=end_altitude,
        wall_time=time.perf_counter() - start,
        dispersion=dispersion,
    )


def _finite_or_none(value: float):
    return None if not math.isfinite(value) else float(value)


def _dt_study_block(rows) -> dict:
    """One temporal model of the dt study: lists over its steps, the `left_out` keys
    included (rows without them, from before they were recorded, leave them out)."""
    block = {"dt_s": [r[0] for r in rows], "std": [r[1] for r in rows]}
    if rows and all(len(r) > 2 for r in rows):
        for key in rows[0][2]:
            block[key] = [r[2][key] for r in rows]
    return block


def left_out(result: EnsembleResult) -> dict:
    """The realizations of an ensemble left out of its statistics for a numerical fault:
    `n_used`, `n_left_out`, `left_out` ({fault kind: count}, every kind of `FAULTS`; a
    realization can have several), `left_out_indices` and `first_left_out_time_s` (the
    earliest first saved time of a fault; None if none)."""
    return {
        "n_used": int(result.n - result.n_faulty),
        "n_left_out": result.n_faulty,
        "left_out": {
            kind: int(np.asarray(result.fault_kinds)[:, k].sum()) for k, kind in enumerate(FAULTS)
        },
        "left_out_indices": [int(i) for i in result.fault_indices],
        "first_left_out_time_s": float(np.min(result.fault_times)) if result.n_faulty else None,
    }


def summary(rep: Reproduction) -> dict:
    """The `summary.json` content (schema in the README)."""
    params, ens, det = rep.params, rep.ensemble, rep.deterministic
    nozzle_exit = engine_state(params)
    t = np.asarray(det.t)
    altitude = np.asarray(det.state.position[:, 0])
    block = {
        "n": ens.n,
        **left_out(ens),
        "seed": ens.seed,
        "time_slices_s": [float(s) for s in ens.slice_times],
    }
    for key, name in SUMMARY_VARIABLES.items():
        samples = ens.slices[:, :, ens.variable(name)]
        tests = [anderson_darling(samples[k]) for k in range(len(ens.slice_times))]
        block[key] = {
            "mean": samples.mean(axis=1).tolist(),
            "std": samples.std(axis=1, ddof=1).tolist(),
            "anderson_darling_stat": [_finite_or_none(test.statistic) for test in tests],
            "anderson_darling_normal_at_5pct": [test.normal_at_5pct for test in tests],
        }
    return {
        "package_version": __version__,
        "preset": rep.preset,
        "spatial": rep.spatial_name,
        "temporal": rep.temporal_name,
        "dt_s": rep.dt,
        "side_load_end_time_s": rep.side_load_end_time,
        "side_load_end_altitude_m": rep.side_load_end_altitude,
        "side_load_sigma_N_at_liftoff": rep.sigma_liftoff,
        "thrust_sea_level_N": float(thrust(nozzle_exit, params.atmosphere.pressure(0.0))),
        "mass_flow_kg_s": float(nozzle_exit.mass_flow),
        "exit_pressure_isentropic_Pa": float(nozzle_exit.pressure),
        "no_side_load": {
            "altitude_m_at_11s": float(np.interp(11.0, t, altitude)),
            "altitude_m_at_25s": float(np.interp(25.0, t, altitude)),
        },
        "ensemble": block,
        "dt_study": {
            "n": rep.dt_study_n,
            "time_s": DT_STUDY_TIME,
            "variable": "wy_rad_s",
            **{name: _dt_study_block(rows) for name, rows in rep.dt_study.items()},
        },
        "wall_time_s": round(rep.wall_time, 2),
        "dispersion": None if rep.dispersion is None else rep.dispersion.as_table(),
    }
