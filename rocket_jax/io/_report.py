"""`REPORT.md`: each quantitative statement of the paper's Sec. IV-V beside our value."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..analysis._stats import equal_variance_pvalue, mean_z_scores
from ..core._atomic import atomic_write
from ..model._separation import exit_ambient_pressure, separation_state


def _verdict(ok: bool) -> str:
    return "agrees" if ok else "differs"


def _rows(rep, summary) -> list[tuple[str, str, str, str]]:
    ens, det, params = rep.ensemble, rep.deterministic, rep.params
    rows = []
    end_t, end_h = rep.side_load_end_time, rep.side_load_end_altitude
    rows.append(
        (
            "Side loads end at about 11 s (Fig. 11b)",
            f"{end_t:.2f} s" if end_t is not None else "not reached",
            _verdict(end_t is not None and 10.0 <= end_t <= 13.0),
            "c = 1.096 calibrated to the published figures (docs/model.md#separation-criterion); the stated c = 0.85 "
            "(`--preset literal`) ends them at about 8 s",
        )
    )
    rows.append(
        (
            "The shock leaves the nozzle at about 3.85 km",
            f"{end_h / 1e3:.3f} km",
            _verdict(abs(end_h - 3850.0) < 100.0),
            "same calibration" if rep.preset == "paper" else "literal c = 0.85",
        )
    )
    npr = float(params.chamber.pressure / params.atmosphere.pressure(0.0))
    rows.append(
        ("NPR = P0/pa at sea level is about 70", f"{npr:.1f}", _verdict(abs(npr - 70) < 3), "")
    )
    thrust = summary["thrust_sea_level_N"]
    sigma = rep.sigma_liftoff
    mean_amplitude = sigma * np.sqrt(np.pi / 2)
    rows.append(
        (
            "Side loads O(10^3 N), thrust O(10^4-10^5 N)",
            f"sigma {sigma:.0f} N, <A> {mean_amplitude:.0f} N at lift-off; "
            f"thrust {thrust / 1e3:.1f} kN",
            _verdict(300 < mean_amplitude < 3000 and 1e4 < thrust < 1e6),
            "",
        )
    )
    pa0 = float(params.atmosphere.pressure(0.0))
    start = separation_state(pa0, params)
    pa_end = float(exit_ambient_pressure(params))
    end = separation_state(pa_end, params)
    drop = 1 - (pa_end - float(end.upstream_pressure)) / (pa0 - float(start.upstream_pressure))
    growth = float(end.radius) / float(start.radius) - 1
    rows.append(
        (
            "Over the side-load period Pi - Pa drops by roughly 39 %",
            f"{100 * drop:.0f} %",
            _verdict(abs(drop - 0.39) < 0.06),
            "the Eq. 49 closure with Table I; no free parameter left to tune",
        )
    )
    rows.append(
        (
            "... while the nozzle radius R at the shock increases by only 18 %",
            f"{100 * growth:.0f} % ({float(start.radius):.3f} m to {float(end.radius):.3f} m)",
            _verdict(abs(growth - 0.18) < 0.03),
            "R ends at the exit radius 0.25 m, so 18 % needs R = 0.212 m at sea level; "
            "Eq. 49 with Table I gives 0.203 m (docs/model.md)",
        )
    )
    y, z = ens.variable("Y_m"), ens.variable("Z_m")
    one_y = float(np.asarray(ens.kept.state.position[0, -1, 1]))
    one_z = float(np.asarray(ens.kept.state.position[0, -1, 2]))
    rows.append(
        (
            "Lateral displacements of order 1 km over 25 s (one realisation, Fig. 8); "
            "'several kilometres' (Sec. V)",
            f"realisation 0: |(Y, Z)| = {np.hypot(one_y, one_z) / 1e3:.2f} km; ensemble std "
            f"Y {ens.std[-1, y] / 1e3:.2f} km, Z {ens.std[-1, z] / 1e3:.2f} km at 25 s",
            _verdict(0.3e3 < ens.std[-1, y] < 2e4),
            f"{rep.temporal_name} side loads at dt = {rep.dt * 1e3:g} ms (the spread depends "
            "on the time model, see extra_dt_study.png)",
        )
    )
    x_final = float(np.asarray(det.state.position[-1, 0]))
    ratio = ens.std[-1, y] / x_final
    rows.append(
        (
            "Scale eta(T_f)/X(T_f) = O(10^-2 - 10^-3)",
            f"std Y / X at 25 s = {ratio:.2e}",
            _verdict(1e-3 <= ratio <= 3e-2),
            "the estimate |F_s|/(rho_e v_e^2 A_e) counts the side load only; here most of the "
            "drift comes after it, from the full thrust along the tilted axis"
            if ratio > 3e-2
            else "",
        )
    )
    wx = ens.variable("wx_rad_s")
    roll = float(max(np.max(np.abs(ens.min[:, wx])), np.max(np.abs(ens.max[:, wx]))))
    rows.append(
        (
            "The roll rate stays zero",
            f"max |w_x| = {roll:g} rad/s",
            _verdict(roll == 0.0),
            "Eq. 23 has no forcing",
        )
    )
    block = summary["ensemble"]
    normal = [
        (name, k)
        for name in ("y_m", "z_m", "vy_m_s", "vz_m_s", "wy_rad_s", "wz_rad_s")
        for k, ok in enumerate(block[name]["anderson_darling_normal_at_5pct"])
        if ok
    ]
    total = 6 * len(ens.slice_times)
    rows.append(
        (
            "y, z, vy, vz, w_y, w_z are Gaussian at 1, 2.5, 7, 15, 25 s (Anderson-Darling)",
            f"{len(normal)} of {total} accepted at 5 % (N = {ens.n})",
            _verdict(len(normal) >= 0.8 * total),
            "a test at 5 % rejects 1 in 20 true normals by chance",
        )
    )
    wy = ens.variable("wy_rad_s")
    i_end = int(np.argmin(np.abs(ens.t - (end_t or 11.0))))
    peak = int(np.argmax(ens.std[:, wy]))
    rows.append(
        (
            "Variance of w_y grows while the shock is inside, then decays",
            f"std w_y peaks at {ens.t[peak]:.1f} s ({ens.std[peak, wy]:.3f} rad/s); "
            f"{ens.std[i_end, wy]:.3f} at the end of the side loads, {ens.std[-1, wy]:.3f} at 25 s",
            _verdict(ens.std[-1, wy] < ens.std[peak, wy] and ens.std[1, wy] < ens.std[peak, wy]),
            "jet damping makes the rates mean-reverting once the load stops",
        )
    )
    vy = ens.variable("vY_m_s")
    after = ens.t > (end_t or 11.0) + 1.0
    altitude = np.asarray(det.state.position[:, 0])[: len(ens.t)]
    slope = np.polyfit(np.log(altitude[after]), np.log(ens.std[after, vy] ** 2), 1)[0]
    rows.append(
        (
            "Lateral velocity variance grows at an approximately quadratic rate with altitude",
            f"var(v_Y) ~ altitude^{slope:.2f} after the side loads",
            _verdict(1.5 <= slope <= 2.5),
            "fit of log var(v_Y) against log X for t > end + 1 s",
        )
    )
    k = -1
    fy = ens.slices[k, :, ens.variable("Y_m")]
    fz = ens.slices[k, :, ens.variable("Z_m")]
    f_ratio, p = equal_variance_pvalue(fy, fz)
    rows.append(
        (
            "No preference between y and z",
            f"var Y / var Z at 25 s = {f_ratio:.3f} (F-test p = {p:.2f})",
            _verdict(p > 0.01),
            "",
        )
    )
    mean_wy = block["wy_rad_s"]["mean"]
    std_wy = block["wy_rad_s"]["std"]
    z_scores = mean_z_scores(np.asarray(mean_wy), np.asarray(std_wy), ens.n, 0.0)
    rows.append(
        (
            "Mean w_y tends to the no-side-load history (zero)",
            "mean/SE at the slices: " + ", ".join(f"{v:+.1f}" for v in z_scores),
            _verdict(all(abs(v) < 3.5 for v in z_scores)),
            "",
        )
    )
    vx = ens.variable("vX_m_s")
    vx_nominal = float(np.asarray(det.state.velocity[-1, 0]))
    dvx = ens.mean[-1, vx] - vx_nominal
    slight = bool(dvx < 0 and abs(dvx) < 0.05 * vx_nominal)
    rows.append(
        (
            "The vertical ascent velocity is slightly lower with side loads (Fig. 9a)",
            f"mean v_X(25 s) - nominal = {dvx:.1f} m/s ({100 * dvx / vx_nominal:+.1f} %)",
            _verdict(slight),
            "lower, as momentum goes into the lateral directions"
            + (
                ""
                if slight
                else "; by more than 'slightly': the tilt that drives the lateral drift"
            ),
        )
    )
    pe = summary["exit_pressure_isentropic_Pa"]
    h_equal = float(params.atmosphere.altitude_from_pressure(pe))
    rows.append(
        (
            "The isentropic exit pressure stays below ambient up to about 30 km (Fig. 7)",
            f"p_e = {pe / 1e3:.1f} kPa equals ambient at {h_equal / 1e3:.1f} km",
            "differs",
            "Table I (area ratio 25, gamma 1.34) gives 16.3 kPa; no reading of Table I reconciles "
            "it (docs/model.md#exit-pressure); reported, not tuned",
        )
    )
    return rows


def write_report(rep, summary, path: str | os.PathLike) -> Path:
    """Write REPORT.md for a `paper.Reproduction` and its summary."""
    lines = [
        "# Paper reproduction report",
        "",
        f"`rocket-jax paper`: preset `{rep.preset}`, spatial `{rep.spatial_name}`, temporal "
        f"`{rep.temporal_name}`, dt = {rep.dt * 1e3:g} ms, N = {rep.ensemble.n}, seed "
        f"{rep.ensemble.seed}, rocket_jax {summary['package_version']}; computed in "
        f"{rep.wall_time:.0f} s.",
        "",
        "| paper (Sec. IV-V) | this run | verdict | reason / note |",
        "| --- | --- | --- | --- |",
    ]
    lines += [
        "| " + " | ".join(cell.replace("|", "\\|") for cell in row) + " |"
        for row in _rows(rep, summary)
    ]
    lines += [
        "",
        "Figures: `fig05`-`fig16` follow the paper's numbering; `extra_dt_study.png` shows the",
        "spread of w_y at 11 s against dt for `per_step` and `ou`, `extra_separation_line.png`",
        "one random separation line, `extra_amplitude_histogram.png` the amplitude against",
        "the Rayleigh density.",
        "",
    ]
    return atomic_write(path, lambda tmp: tmp.write_text("\n".join(lines)))
