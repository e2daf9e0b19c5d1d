"""Figures of `rocket-jax paper`: the paper's Figs. 5-16 and three beyond it (PNG).

matplotlib and scipy are imported when a figure is drawn, not with the package: a
process that draws none (an ensemble, a flight) starts about a second sooner."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..model._state import VARIABLES
from ._files import pyplot, save_figure

NO_LOAD = dict(color="black", ls="--", lw=1.2, label="no side load")
ONE = dict(color="tab:blue", lw=1.0, label="one realization")


def _save(fig, path: Path) -> Path:
    return save_figure(fig, path, dpi=110)


def _mark_end(ax, rep, vertical=True):
    if rep.side_load_end_time is not None and vertical:
        ax.axvline(
            rep.side_load_end_time, color="tab:red", ls=":", lw=1, label="shock leaves nozzle"
        )


def _columns(states):
    """The state columns of `states` (`VARIABLES` order) by their `VARIABLES` names."""
    return {name: states[..., k] for k, name in enumerate(VARIABLES)}


def _one(rep):
    kept = rep.ensemble.kept
    return np.asarray(kept.t[0]), _columns(np.asarray(kept.state.as_array()[0]))


def _det(rep):
    return np.asarray(rep.deterministic.t), _columns(np.asarray(rep.deterministic.state.as_array()))


def fig05(rep, path):
    kept = rep.ensemble.kept
    altitude = np.asarray(kept.state.position[0, :, 0]) / 1e3
    force = np.asarray(kept.side_force[0])
    on = force[:, 0] != 0
    prof = rep.separation_profile
    sigma = prof.sigma_N
    plt = pyplot()
    fig, axes = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    for ax, k, name in zip(axes, (0, 1), ("F_sy", "F_sz"), strict=True):
        ax.plot(altitude[on], force[on, k], lw=0.4, color="tab:blue", label="every 10th step")
        for sign in (1, -1):
            ax.plot(
                prof.altitude_m / 1e3,
                sign * sigma,
                "r--",
                lw=1,
                label="± sigma(H), Eqs. 36, 48" if sign == 1 else None,
            )
        ax.set_ylabel(f"{name} [N]")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8, loc="upper right")
    axes[0].set_title(f"Fig. 5: side-load components of one realization ({rep.temporal_name})")
    axes[-1].set_xlabel("altitude [km]")
    return _save(fig, path)


def fig06(rep, path):
    prof, nozzle = rep.separation_profile, rep.params.nozzle
    x_cm, r_cm = prof.axial_position_m * 100, prof.radius_m * 100
    h_km = prof.altitude_m / 1e3
    plt = pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(13, 4))
    length = float(nozzle.length) * 100
    axes[0].plot(
        [0, length],
        [float(nozzle.throat_radius) * 100, float(nozzle.exit_radius) * 100],
        color="gray",
        lw=2,
        label="nozzle wall",
    )
    points = axes[0].scatter(x_cm, r_cm, c=h_km, s=12, cmap="viridis", label="shock")
    fig.colorbar(points, ax=axes[0], label="altitude [km]")
    axes[0].set(
        xlabel="X_shock [cm] (from throat)", ylabel="R_shock [cm]", title="(a) shock in the nozzle"
    )
    axes[0].legend(fontsize=8)
    axes[1].plot(h_km, x_cm)
    axes[1].axhline(length, color="gray", ls="--", label="nozzle exit")
    axes[1].set(xlabel="altitude [km]", ylabel="X_shock [cm]", title="(b) axial position")
    axes[1].legend(fontsize=8)
    axes[2].plot(h_km, r_cm)
    axes[2].axhline(float(nozzle.exit_radius) * 100, color="gray", ls="--", label="exit radius")
    axes[2].set(xlabel="altitude [km]", ylabel="R_shock [cm]", title="(c) radius")
    axes[2].legend(fontsize=8)
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.suptitle("Fig. 6: mean separation line (shock) location")
    return _save(fig, path)


def fig07(rep, path):
    prof, ambient = rep.separation_profile, rep.pressure_profile
    h = ambient.altitude_m
    pa = ambient.ambient_pressure_Pa / 1e3
    pe = rep.exit_pressure / 1e3
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.5))
    ax.plot(h / 1e3, pa, label="p_a, ambient")
    ax.plot(
        prof.altitude_m / 1e3,
        prof.downstream_pressure_Pa / 1e3,
        label="p_e, exit pressure post-shock (c p_a)",
    )
    ax.plot(
        prof.altitude_m / 1e3,
        prof.upstream_pressure_Pa / 1e3,
        label="p_e,up,shock = P_i, upstream of the shock",
    )
    ax.axhline(pe, color="gray", ls="--", label=f"isentropic exit pressure {pe:.1f} kPa")
    ax.axvline(
        rep.side_load_end_altitude / 1e3, color="tab:red", ls=":", label="shock leaves nozzle"
    )
    ax.set(xlabel="altitude [km]", ylabel="pressure [kPa]", title="Fig. 7: pressures vs altitude")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)


def _single_vs_nominal(rep, path, keys, labels, title):
    t1, one = _one(rep)
    t0, det = _det(rep)
    plt = pyplot()
    fig, axes = plt.subplots(len(keys), 1, figsize=(7, 2.4 * len(keys)), sharex=True)
    for ax, key, label in zip(np.atleast_1d(axes), keys, labels, strict=True):
        if key == "r":
            ax.plot(t1, np.sqrt(one["X_m"] ** 2 + one["Y_m"] ** 2 + one["Z_m"] ** 2) / 1e3, **ONE)
            ax.plot(
                t0, np.sqrt(det["X_m"] ** 2 + det["Y_m"] ** 2 + det["Z_m"] ** 2) / 1e3, **NO_LOAD
            )
        else:
            scale = 1e3 if key in ("X_m", "Y_m", "Z_m") else 1.0
            ax.plot(t1, one[key] / scale, **ONE)
            ax.plot(t0, det[key] / scale, **NO_LOAD)
        _mark_end(ax, rep)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    np.atleast_1d(axes)[0].legend(fontsize=8)
    np.atleast_1d(axes)[0].set_title(title)
    np.atleast_1d(axes)[-1].set_xlabel("time t [s]")
    return _save(fig, path)


def fig08(rep, path):
    return _single_vs_nominal(
        rep,
        path,
        ("X_m", "Y_m", "Z_m", "r"),
        ("X [km]", "Y [km]", "Z [km]", "r_o [km]"),
        "Fig. 8: position",
    )


def fig09(rep, path):
    return _single_vs_nominal(
        rep,
        path,
        ("vX_m_s", "vY_m_s", "vZ_m_s"),
        ("v_X [m/s]", "v_Y [m/s]", "v_Z [m/s]"),
        "Fig. 9: velocity",
    )


def fig11(rep, path):
    return _single_vs_nominal(
        rep,
        path,
        ("wx_rad_s", "wy_rad_s", "wz_rad_s"),
        ("w_x roll [rad/s]", "w_y yaw [rad/s]", "w_z pitch [rad/s]"),
        "Fig. 11: body rates",
    )


def fig10(rep, path):
    t1, one = _one(rep)
    t0, det = _det(rep)
    r1 = np.sqrt(one["X_m"] ** 2 + one["Y_m"] ** 2 + one["Z_m"] ** 2)
    r0 = np.sqrt(det["X_m"] ** 2 + det["Y_m"] ** 2 + det["Z_m"] ** 2)
    v1 = np.sqrt(one["vX_m_s"] ** 2 + one["vY_m_s"] ** 2 + one["vZ_m_s"] ** 2)
    v0 = np.sqrt(det["vX_m_s"] ** 2 + det["vY_m_s"] ** 2 + det["vZ_m_s"] ** 2)
    ok = r0 > 0
    plt = pyplot()
    fig, axes = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    axes[0].plot(t1[ok], 100 * np.abs(r1[ok] - r0[ok]) / r0[ok])
    axes[0].set_ylabel("path change [%]")
    ok = v0 > 0
    axes[1].plot(t1[ok], 100 * np.abs(v1[ok] - v0[ok]) / v0[ok])
    axes[1].set_ylabel("speed change [%]")
    for ax in axes:
        _mark_end(ax, rep)
        ax.grid(alpha=0.3)
    axes[0].set_title("Fig. 10: |r_o - r_o,NO| / r_o,NO and ||v_o| - |v_o|_NO| / |v_o|_NO")
    axes[1].set_xlabel("time t [s]")
    return _save(fig, path)


def fig12(rep, path):
    kept = rep.ensemble.kept
    t = np.asarray(kept.t[0])
    wy = np.asarray(kept.state.omega[:, :, 1])
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(8, 4.5))
    ax.plot(t, wy.T, lw=0.3, color="tab:blue", alpha=0.5)
    for s in rep.ensemble.slices.times:
        ax.axvline(s, color="tab:red", lw=1)
    ax.set(
        xlabel="time t [s]",
        ylabel="w_y [rad/s]",
        title=f"Fig. 12: w_y of {wy.shape[0]} realizations, time slices in red",
    )
    ax.grid(alpha=0.3)
    return _save(fig, path)


def _mean_sigma(rep, path, names, labels, title, scale=None):
    ens = rep.ensemble
    plt = pyplot()
    fig, axes = plt.subplots(len(names), 1, figsize=(7, 2.6 * len(names)), sharex=True)
    for ax, name, label in zip(np.atleast_1d(axes), names, labels, strict=True):
        c = ens.variable(name)
        s = 1.0 if scale is None else scale.get(name, 1.0)
        mean, std = ens.moments.mean[:, c] / s, ens.moments.std[:, c] / s
        ax.plot(ens.moments.t, mean, color="black", label="mean")
        ax.fill_between(
            ens.moments.t, mean - std, mean + std, color="tab:blue", alpha=0.3, label="mean ± sigma"
        )
        _mark_end(ax, rep)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    np.atleast_1d(axes)[0].legend(fontsize=8)
    np.atleast_1d(axes)[0].set_title(f"{title} (N = {ens.n})")
    np.atleast_1d(axes)[-1].set_xlabel("time t [s]")
    return _save(fig, path)


def fig13(rep, path):
    return _mean_sigma(
        rep,
        path,
        ("wy_rad_s", "wz_rad_s"),
        ("w_y [rad/s]", "w_z [rad/s]"),
        "Fig. 13: mean ± sigma of the yaw and pitch rates",
    )


def fig15(rep, path):
    scale = {"Y_m": 1e3, "Z_m": 1e3}
    return _mean_sigma(
        rep,
        path,
        ("Y_m", "Z_m", "vY_m_s", "vZ_m_s"),
        ("Y [km]", "Z [km]", "v_Y [m/s]", "v_Z [m/s]"),
        "Fig. 15: mean ± sigma of lateral position and velocity",
        scale,
    )


def _probability_plots(rep, path, names, labels, title):
    ens = rep.ensemble
    slices = ens.slices.times
    from scipy import stats

    plt = pyplot()
    fig, axes = plt.subplots(len(names), len(slices), figsize=(3.0 * len(slices), 2.8 * len(names)))
    axes = np.atleast_2d(axes)
    for row, (name, label) in enumerate(zip(names, labels, strict=True)):
        for col, time_s in enumerate(slices):
            ax = axes[row, col]
            samples = ens.slices.states[col, :, ens.variable(name)]
            (quantiles, ordered), (slope, intercept, _) = stats.probplot(samples, dist="norm")
            ax.plot(quantiles, ordered, ".", ms=2)
            ax.plot(quantiles, slope * quantiles + intercept, "r-", lw=1)
            ax.set_title(f"{label}, t = {time_s:g} s", fontsize=9)
            ax.tick_params(labelsize=7)
            if col == 0:
                ax.set_ylabel("ordered samples", fontsize=8)
            if row == len(names) - 1:
                ax.set_xlabel("normal quantiles", fontsize=8)
    fig.suptitle(title)
    return _save(fig, path)


def fig14(rep, path):
    return _probability_plots(
        rep,
        path,
        ("wy_rad_s", "wz_rad_s"),
        ("w_y [rad/s]", "w_z [rad/s]"),
        "Fig. 14: normal probability plots of w_y and w_z",
    )


def fig16(rep, path):
    return _probability_plots(
        rep,
        path,
        ("Y_m", "Z_m", "vY_m_s", "vZ_m_s"),
        ("y [m]", "z [m]", "v_y [m/s]", "v_z [m/s]"),
        "Fig. 16: normal probability plots of the lateral motion",
    )


def extra_dt_study(rep, path):
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    for name, rows in rep.dt_study.items():
        dts = np.array([r.dt for r in rows]) * 1e3
        std = np.array([r.std for r in rows])
        ax.loglog(dts, std, "o-", label=name)
    rows = rep.dt_study["per_step"]
    steps = np.array([r.dt for r in rows])
    ref = rows[0].std * np.sqrt(steps / rows[0].dt)
    ax.loglog(steps * 1e3, ref, "k:", label="∝ sqrt(dt)")
    ax.set(
        xlabel="integration step dt [ms]",
        ylabel="std of w_y at 11 s [rad/s]",
        title=f"Spread of w_y at 11 s vs dt (N = {rep.dt_study_n} each)",
    )
    ax.grid(alpha=0.3, which="both")
    ax.legend()
    return _save(fig, path)


def extra_separation_line(rep, path):
    line, nozzle = rep.line, rep.params.nozzle
    phi, s = line.phi, line.s
    x = float(line.axial) + s
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
    axes[0].plot(np.degrees(phi), x * 100, "o-", ms=3, label="instantaneous line s(phi)")
    axes[0].axhline(float(line.axial) * 100, color="black", ls="--", label="mean x_s")
    axes[0].axhline(float(nozzle.length) * 100, color="gray", ls=":", label="nozzle exit")
    axes[0].set(
        xlabel="azimuth phi [deg]",
        ylabel="axial position from throat [cm]",
        title="one random separation line at lift-off (64 segments)",
    )
    axes[0].legend(fontsize=8)
    axes[0].grid(alpha=0.3)
    axes[1].remove()
    polar = fig.add_subplot(1, 2, 2, projection="polar")
    ring = np.append(phi, phi[0])
    polar.plot(ring, np.append(x, x[0]) * 100, "o-", ms=2, lw=1, label="separation line")
    polar.plot(ring, np.full(ring.shape, float(line.axial) * 100), "k--", lw=1, label="mean x_s")
    polar.plot(
        ring,
        np.full(ring.shape, float(nozzle.length) * 100),
        ":",
        color="gray",
        label="nozzle exit",
    )
    polar.set_rlim(0, max(x.max(), float(nozzle.length)) * 110)
    force = line.force
    polar.set_title(
        f"axial position [cm] around the nozzle;\nthis line's load (F_sy, F_sz) = "
        f"({force[0]:.0f}, {force[1]:.0f}) N",
        fontsize=10,
    )
    polar.legend(fontsize=7, loc="lower right")
    return _save(fig, path)


def extra_amplitude_histogram(rep, path):
    amplitude = np.hypot(rep.loads[:, 0], rep.loads[:, 1])
    sigma = rep.sigma_liftoff
    a = np.linspace(0, amplitude.max(), 300)
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    ax.hist(
        amplitude,
        bins=80,
        density=True,
        alpha=0.6,
        label=f"{amplitude.size} draws ({rep.spatial_name})",
    )
    ax.plot(
        a,
        a / sigma**2 * np.exp(-(a**2) / (2 * sigma**2)),
        "r-",
        label=f"Rayleigh, sigma = {sigma:.0f} N (Eq. 33)",
    )
    ax.set(
        xlabel="side-load amplitude A [N]",
        ylabel="probability density [1/N]",
        title="Side-load amplitude at lift-off",
    )
    ax.legend()
    ax.grid(alpha=0.3)
    return _save(fig, path)


FIGURES = {
    "fig05_side_loads.png": fig05,
    "fig06_shock_location.png": fig06,
    "fig07_pressures.png": fig07,
    "fig08_position.png": fig08,
    "fig09_velocity.png": fig09,
    "fig10_percent_change.png": fig10,
    "fig11_body_rates.png": fig11,
    "fig12_wy_ensemble.png": fig12,
    "fig13_rates_mean_sigma.png": fig13,
    "fig14_normal_probability_rates.png": fig14,
    "fig15_lateral_mean_sigma.png": fig15,
    "fig16_normal_probability_lateral.png": fig16,
    "extra_dt_study.png": extra_dt_study,
    "extra_separation_line.png": extra_separation_line,
    "extra_amplitude_histogram.png": extra_amplitude_histogram,
}


def write_all(rep, out: Path) -> list[Path]:
    return [function(rep, out / name) for name, function in FIGURES.items()]
