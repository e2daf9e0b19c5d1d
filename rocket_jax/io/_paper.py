"""Files of `rocket-jax paper`: the figures, `summary.json` and `REPORT.md`."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .._version import __version__
from ..analysis._paper import (
    DT_STUDY_TIME,
    ENSEMBLE_BLOCK_KEYS,
    Reproduction,
    left_out,
    slice_statistics,
)
from ._figures import write_all
from ._files import write_json
from ._json import json_float
from ._report import write_report


def write_paper(rep: Reproduction, out: str | Path, data: dict | None = None) -> list[Path]:
    """Write figures, `summary.json` and `REPORT.md` into `out` (`data`: the `summary`
    of `rep`, where the caller has it already)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = write_all(rep, out)
    data = summary(rep) if data is None else data
    paths.append(write_json(out / "summary.json", data))
    paths.append(write_report(rep, data, out / "REPORT.md"))
    return paths


def _dt_study_block(rows) -> dict:
    """One temporal model of the dt study (`DtStudyRow`s): lists over its steps, with the
    `left_out` keys."""
    block = {"dt_s": [r.dt for r in rows], "std": [r.std for r in rows]}
    if rows:
        for key in rows[0].left_out:
            block[key] = [r.left_out[key] for r in rows]
    return block


def summary(rep: Reproduction) -> dict:
    """The `summary.json` content (schema in the README)."""
    ens, det = rep.ensemble, rep.deterministic
    t = np.asarray(det.t)
    altitude = np.asarray(det.state.position[:, 0])
    block = {
        "n": ens.n,
        **left_out(ens),
        "seed": ens.seed,
        "time_slices_s": [float(s) for s in ens.slices.times],
    }
    for name, key in ENSEMBLE_BLOCK_KEYS.items():
        stats = slice_statistics(ens, name)
        block[key] = {
            "mean": stats.mean.tolist(),
            "std": stats.std.tolist(),
            "anderson_darling_stat": [json_float(test.statistic) for test in stats.normality],
            "anderson_darling_normal_at_5pct": [test.normal_at_5pct for test in stats.normality],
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
        "thrust_sea_level_N": rep.thrust_sea_level,
        "mass_flow_kg_s": rep.mass_flow,
        "exit_pressure_isentropic_Pa": rep.exit_pressure,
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
