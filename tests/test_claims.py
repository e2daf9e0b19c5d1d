"""The paper's claims (`rocket_jax.analysis._claims`), each on small synthetic inputs
whose verdict is known in advance: agreeing and differing inputs, and both sides of the
claim's named tolerance. Claims that need real physics use `presets.paper()` with an
expectation worked out here from Table I and the NASA Glenn formulas, not by the code
under test."""

import dataclasses
import math
from types import SimpleNamespace

import numpy as np
import pytest
from scipy import stats

import rocket_jax as rj
from rocket_jax.analysis import _claims as claims
from rocket_jax.model._state import VARIABLES

COL = {name: k for k, name in enumerate(VARIABLES)}
T = np.round(np.arange(0.0, 25.0 + 1e-9, 0.1), 10)  # saved times [s]
SLICE_TIMES = np.array([1.0, 2.5, 7.0, 15.0, 25.0])


def ensemble(n=100, faults=(), t=T, slices=None, **columns):
    """An `EnsembleResult` with zero statistics except `columns`: {"std": {"Y_m": array
    over t}, ...}; `faults` the indices of left-out realizations (below the pad)."""
    stats_ = {key: np.zeros((len(t), len(VARIABLES))) for key in ("mean", "std", "min", "max")}
    for key, values in columns.items():
        for name, series in values.items():
            stats_[key][:, COL[name]] = series
    used = n - len(faults)
    if slices is None:
        slices = np.zeros((len(SLICE_TIMES), used, len(VARIABLES)))
    position = np.zeros((1, len(t), 3))
    position[0, -1] = (20e3, 3e3, 4e3)  # |(Y, Z)| = 5 km at 25 s
    return rj.EnsembleResult(
        n=n,
        seed=0,
        moments=rj.TimeStatistics(t=t, **stats_),
        slices=rj.SliceStates(times=SLICE_TIMES, states=slices),
        kept_indices=np.array([0]),
        kept=SimpleNamespace(state=SimpleNamespace(position=position)),
        faults=rj.FaultedRealizations(
            indices=np.asarray(faults, np.int64),
            times=np.full(len(faults), 23.7),
            kinds=np.tile([False, True, False], (len(faults), 1)).astype(bool),
        ),
    )


def trajectory(x=None, vx=None, t=T):
    """A no-side-load flight: altitude `x` and vertical velocity `vx` over `t`."""
    position = np.zeros((len(t), 3))
    velocity = np.zeros((len(t), 3))
    position[:, 0] = 100.0 + 1000.0 * t if x is None else x
    velocity[:, 0] = 1000.0 if vx is None else vx
    return SimpleNamespace(t=t, state=SimpleNamespace(position=position, velocity=velocity))


def rep(**fields):
    base = dict(
        preset="paper",
        temporal_name="per_step",
        dt=1e-3,
        params=None,
        ensemble=ensemble(),
        deterministic=trajectory(),
        sigma_liftoff=780.0,
        side_load_end_time=11.0,
        side_load_end_altitude=3850.0,
    )
    return SimpleNamespace(**(base | fields))


def glenn_pressure(h):
    """NASA Glenn pressure [Pa] at altitude h [m] (the paper's Ref. 32)."""
    if h < 11e3:
        return 101.29e3 * ((15.04 - 0.00649 * h + 273.1) / 288.08) ** 5.256
    if h < 25e3:
        return 22.65e3 * math.exp(1.73 - 0.000157 * h)
    return 2.488e3 * ((-131.21 + 0.00299 * h + 273.1) / 216.6) ** -11.388


def agrees(claim, r):
    return claim.evaluate(r).agrees


# ---------------------------------------------------------------- the registry


def test_claims_are_registered_once_in_report_order():
    keys = [c.key for c in claims.CLAIMS]
    assert keys == [
        "side_load_end_time",
        "shock_exit_altitude",
        "npr_sea_level",
        "load_and_thrust_scale",
        "pressure_difference_drop",
        "radius_growth",
        "lateral_displacement",
        "drift_scale",
        "roll_rate_zero",
        "gaussian_slices",
        "wy_variance_peak",
        "lateral_velocity_quadratic",
        "no_axis_preference",
        "mean_wy_zero",
        "ascent_velocity_lower",
        "exit_pressure_altitude",
    ]
    assert all(c.statement and c.tolerance for c in claims.CLAIMS)
    assert {c.key for c in claims.CLAIMS if c.ensemble} == set(keys[6:15])


def test_ensemble_claims_state_how_many_realizations_they_hold():
    """n = 100 with 3 left out: every claim that reads ensemble statistics says N = 97."""
    ens = ensemble(
        faults=(4, 5, 6),
        std={"Y_m": np.full(len(T), 1e3), "vY_m_s": 1.0 + T, "wy_rad_s": 1.0 + np.sin(T / 8)},
        mean={"vX_m_s": np.full(len(T), 990.0)},
    )
    rng = np.random.default_rng(0)
    ens = dataclasses.replace(
        ens, slices=rj.SliceStates(times=SLICE_TIMES, states=rng.normal(size=(5, 97, 12)))
    )
    for claim in claims.CLAIMS:
        if claim.ensemble:
            text = claim.evaluate(rep(ensemble=ens)).value_text
            assert "N = 97" in text and "N = 100" not in text, claim.key
    assert claims.n_used(ens) == 97


# ---------------------------------------------------------------- geometry and engine


@pytest.mark.parametrize(
    "end, ok", [(9.99, False), (10.0, True), (11.26, True), (13.0, True), (13.01, False)]
)
def test_side_load_end_time(end, ok):
    finding = claims.side_load_end_time.evaluate(rep(side_load_end_time=end))
    assert finding.agrees is ok and finding.value_text == f"{end:.2f} s"
    assert "docs/model.md#separation-criterion" in finding.reason


def test_side_load_end_time_not_reached_differs():
    finding = claims.side_load_end_time.evaluate(rep(side_load_end_time=None))
    assert finding.value_text == "not reached" and not finding.agrees


@pytest.mark.parametrize(
    "h, ok", [(3850.0, True), (3749.9, False), (3750.1, True), (3949.9, True), (3950.1, False)]
)
def test_shock_exit_altitude(h, ok):
    assert agrees(claims.shock_exit_altitude, rep(side_load_end_altitude=h)) is ok
    literal = claims.shock_exit_altitude.evaluate(rep(preset="literal"))
    assert literal.reason == "literal c = 0.85"


def constant_pressure_params(chamber_pressure, sea_level=1e5):
    return SimpleNamespace(
        chamber=SimpleNamespace(pressure=chamber_pressure),
        atmosphere=SimpleNamespace(pressure=lambda h: sea_level),
    )


@pytest.mark.parametrize(
    "npr, ok", [(70.0, True), (66.99, False), (67.01, True), (72.99, True), (73.01, False)]
)
def test_npr_tolerance(npr, ok):
    assert agrees(claims.npr_sea_level, rep(params=constant_pressure_params(npr * 1e5))) is ok


def test_npr_of_table_one(paper):
    """P0 = 7 MPa over NASA Glenn's sea-level 101.40 kPa is 69.0; 10 % more P0 is 75.9."""
    expected = 7.0e6 / glenn_pressure(0.0)
    finding = claims.npr_sea_level.evaluate(rep(params=paper))
    assert finding.value_text == f"{expected:.1f}" == "69.0" and finding.agrees
    hotter = rj.with_value(paper, "chamber.pressure", 7.7e6)
    assert claims.npr_sea_level.evaluate(rep(params=hotter)).value_text == "75.9"
    assert not agrees(claims.npr_sea_level, rep(params=hotter))


@pytest.mark.parametrize(
    "amplitude, thrust, ok",
    [
        (1000.0, 75e3, True),
        (299.0, 75e3, False),
        (301.0, 75e3, True),
        (2999.0, 75e3, True),
        (3001.0, 75e3, False),
        (1000.0, 0.99e4, False),
        (1000.0, 1.01e4, True),
        (1000.0, 0.99e6, True),
        (1000.0, 1.01e6, False),
    ],
)
def test_load_and_thrust_scale(amplitude, thrust, ok):
    sigma = amplitude / math.sqrt(math.pi / 2)  # Rayleigh mean sigma sqrt(pi/2)
    finding = claims.load_and_thrust_scale.evaluate(
        rep(sigma_liftoff=sigma, thrust_sea_level=thrust)
    )
    assert finding.agrees is ok
    assert f"<A> {amplitude:.0f} N" in finding.value_text
    assert f"thrust {thrust / 1e3:.1f} kN" in finding.value_text


# ---------------------------------------------------------------- the separation span


def test_separation_span_arithmetic():
    span = claims.SeparationSpan(100.0, 40.0, 0.2, 50.0, 35.0, 0.25)
    assert span.drop == pytest.approx(1 - 15 / 60) and span.growth == pytest.approx(0.25)


def span(drop=0.39, growth=0.18):
    """A span with P_a - P_i from 70 kPa to 70 (1 - drop) kPa and R from 0.2 m."""
    return claims.SeparationSpan(1e5, 3e4, 0.2, 5e4, 5e4 - 7e4 * (1 - drop), 0.2 * (1 + growth))


@pytest.mark.parametrize(
    "drop, ok", [(0.39, True), (0.3299, False), (0.3301, True), (0.4499, True), (0.4501, False)]
)
def test_pressure_difference_drop_tolerance(monkeypatch, drop, ok):
    monkeypatch.setattr(claims, "separation_span", lambda params: span(drop=drop))
    finding = claims.pressure_difference_drop.evaluate(rep())
    assert finding.agrees is ok and finding.value_text == f"{100 * drop:.0f} %"


@pytest.mark.parametrize(
    "growth, ok", [(0.18, True), (0.1499, False), (0.1501, True), (0.2099, True), (0.2101, False)]
)
def test_radius_growth_tolerance(monkeypatch, growth, ok):
    monkeypatch.setattr(claims, "separation_span", lambda params: span(growth=growth))
    finding = claims.radius_growth.evaluate(rep())
    assert finding.agrees is ok
    assert finding.value_text.startswith(f"{100 * growth:.0f} % (0.200 m to")


@pytest.mark.slow
def test_separation_span_of_table_one(paper):
    """At the end the line sits at the exit: R = the exit radius 0.25 m and P_i = the
    isentropic exit pressure; at sea level R = 0.203 m (docs/model.md)."""
    s = claims.separation_span(paper)
    exit = rj.exit_state(paper.nozzle, paper.chamber)
    assert s.radius_end == pytest.approx(0.25, rel=1e-9)
    assert s.upstream_end == pytest.approx(float(exit.pressure), rel=1e-6)
    assert s.ambient_start == pytest.approx(glenn_pressure(0.0), rel=1e-12)
    assert s.radius_start == pytest.approx(0.203, abs=5e-4)
    assert claims.pressure_difference_drop.evaluate(rep(params=paper)).agrees  # 35 %
    finding = claims.radius_growth.evaluate(rep(params=paper))
    assert not finding.agrees and finding.value_text == "23 % (0.203 m to 0.250 m)"


@pytest.mark.slow
def test_radius_growth_agrees_with_an_exit_radius_18_percent_above_the_sea_level_one(paper):
    """R at sea level (0.203 m) comes from the throat and Eq. 49, not the exit radius:
    an exit radius of 1.18 x 0.203 m makes the growth 18 %, one of 1.25 x 0.203 m 25 %."""
    near = rj.with_value(paper, "nozzle.exit_radius", 1.18 * 0.203)
    far = rj.with_value(paper, "nozzle.exit_radius", 1.25 * 0.203)
    assert claims.radius_growth.evaluate(rep(params=near)).value_text.startswith("18 %")
    assert agrees(claims.radius_growth, rep(params=near))
    assert not agrees(claims.radius_growth, rep(params=far))


# ---------------------------------------------------------------- lateral motion


@pytest.mark.parametrize(
    "std_y, ok", [(1e3, True), (299.9, False), (300.1, True), (19_999.0, True), (20_001.0, False)]
)
def test_lateral_displacement(std_y, ok):
    ens = ensemble(std={"Y_m": np.full(len(T), std_y), "Z_m": np.full(len(T), 2e3)})
    finding = claims.lateral_displacement.evaluate(rep(ensemble=ens))
    assert finding.agrees is ok
    assert finding.value_text == (
        f"realization 0: |(Y, Z)| = 5.00 km; ensemble std Y {std_y / 1e3:.2f} km, "
        "Z 2.00 km at 25 s; N = 100"
    )
    assert finding.reason.startswith("per_step side loads at dt = 1 ms")


def test_lateral_displacement_marks_a_left_out_realization():
    finding = claims.lateral_displacement.evaluate(rep(ensemble=ensemble(faults=(0, 3))))
    assert finding.value_text.startswith("realization 0 (left out): |(Y, Z)| = 5.00 km;")
    assert finding.value_text.endswith("; N = 98")
    finding = claims.lateral_displacement.evaluate(rep(ensemble=ensemble(faults=(3,))))
    assert finding.value_text.startswith("realization 0: |(Y, Z)|")


@pytest.mark.parametrize(
    "std_y, ok", [(100.0, True), (9.99, False), (10.0, True), (300.0, True), (300.1, False)]
)
def test_drift_scale(std_y, ok):
    """X(25 s) = 10 km, so the bounds 1e-3 and 3e-2 are std Y = 10 m and 300 m."""
    x = np.full(len(T), 1e4)
    ens = ensemble(std={"Y_m": np.full(len(T), std_y)})
    finding = claims.drift_scale.evaluate(rep(ensemble=ens, deterministic=trajectory(x=x)))
    assert finding.agrees is ok
    assert bool(finding.reason) is (std_y / 1e4 > 3e-2)  # the explanation of a large drift


@pytest.mark.parametrize(
    "low, high, ok", [(0.0, 0.0, True), (0.0, 1e-12, False), (-1e-12, 0.0, False)]
)
def test_roll_rate_zero(low, high, ok):
    series = np.zeros(len(T))
    ens = ensemble(
        min={"wx_rad_s": np.where(T == 7.0, low, series)},
        max={"wx_rad_s": np.where(T == 7.0, high, series)},
    )
    assert agrees(claims.roll_rate_zero, rep(ensemble=ens)) is ok


def standard_sample(n: int) -> np.ndarray:
    """n values at the normal quantiles (k + 1/2) / n, scaled to mean 0 and std 1 (ddof 1):
    as normal as n values can be, so the Anderson-Darling test accepts them surely."""
    x = stats.norm.ppf((np.arange(n) + 0.5) / n)
    return (x - x.mean()) / x.std(ddof=1)


@pytest.mark.parametrize("accepted, ok", [(30, True), (24, True), (23, False), (0, False)])
def test_gaussian_slices_need_80_percent(accepted, ok):
    """99 realizations held: a normal cell holds `standard_sample`, a rejected one two
    point masses (-1 and +1), which the test rejects surely; w_x (not one of the six)
    is normal everywhere and must not count."""
    flags = [True] * accepted + [False] * (30 - accepted)
    two_points = np.where(np.arange(99) % 2, 1.0, -1.0)
    slices = np.zeros((5, 99, len(VARIABLES)))
    for k, name in enumerate(claims.NORMALITY_VARIABLES):
        for j in range(5):
            slices[j, :, COL[name]] = standard_sample(99) if flags[5 * k + j] else two_points
    slices[:, :, COL["wx_rad_s"]] = standard_sample(99)
    finding = claims.gaussian_slices.evaluate(rep(ensemble=ensemble(faults=(1,), slices=slices)))
    assert finding.agrees is ok
    assert finding.value_text == f"{accepted} of 30 accepted at 5 % (N = 99)"


def test_wy_variance_peak():
    hump = 0.03 * np.exp(-(((T - 11.0) / 4.0) ** 2))
    finding = claims.wy_variance_peak.evaluate(rep(ensemble=ensemble(std={"wy_rad_s": hump})))
    assert finding.agrees
    assert finding.value_text.startswith("std w_y peaks at 11.0 s (0.030 rad/s); 0.030 at the end")
    growing = 0.001 + 0.001 * T  # the peak is the last value: no decay
    assert not agrees(claims.wy_variance_peak, rep(ensemble=ensemble(std={"wy_rad_s": growing})))
    early = np.where(T <= 0.1, 0.05, hump)  # the second saved time is the peak: no growth
    assert not agrees(claims.wy_variance_peak, rep(ensemble=ensemble(std={"wy_rad_s": early})))


@pytest.mark.parametrize(
    "slope, ok", [(2.0, True), (1.499, False), (1.501, True), (2.499, True), (2.501, False)]
)
@pytest.mark.parametrize("end", [11.0, None])
def test_lateral_velocity_quadratic(slope, ok, end):
    """var(v_Y) = X^slope after end + 1 s (end None: 11 s); before it, a different law
    that must not enter the fit."""
    x = 100.0 + 1000.0 * T
    std = np.where(T > 12.0, x ** (slope / 2), 1e3 * np.exp(-T))
    ens = ensemble(std={"vY_m_s": std})
    r = rep(ensemble=ens, deterministic=trajectory(x=x), side_load_end_time=end)
    finding = claims.lateral_velocity_quadratic.evaluate(r)
    assert finding.agrees is ok
    assert finding.value_text == f"var(v_Y) ~ altitude^{slope:.2f} after the side loads; N = 100"


def unit_variance(rng, n):
    x = rng.normal(size=n)
    return (x - x.mean()) / x.std(ddof=1)


@pytest.mark.parametrize("p, ok", [(0.5, True), (0.0099, False), (0.0101, True)])
def test_no_axis_preference(p, ok):
    """Samples with exactly the variance ratio whose two-sided F-test p-value is `p`."""
    n = 100
    ratio = stats.f.isf(p / 2, n - 1, n - 1)
    rng = np.random.default_rng(1)
    slices = np.zeros((5, n, 12))
    slices[-1, :, COL["Y_m"]] = unit_variance(rng, n) * np.sqrt(ratio)
    slices[-1, :, COL["Z_m"]] = unit_variance(rng, n)
    finding = claims.no_axis_preference.evaluate(rep(ensemble=ensemble(slices=slices)))
    assert finding.agrees is ok
    assert (
        finding.value_text == f"var Y / var Z at 25 s = {ratio:.3f} (F-test p = {p:.2f}); N = 100"
    )


@pytest.mark.parametrize(
    "z, ok", [(0.0, True), (3.49, True), (-3.49, True), (3.51, False), (-3.51, False)]
)
def test_mean_wy_zero_uses_the_realizations_held(z, ok):
    """N = 99 of 100: mean = z std / sqrt(99). With sqrt(100) instead, 3.49 would read
    3.508 and differ."""
    mean = [0.0] * 4 + [z * 0.02 / math.sqrt(99)]
    slices = np.zeros((5, 99, len(VARIABLES)))
    for j in range(5):  # sample mean `mean[j]`, sample std 0.02 (ddof 1)
        slices[j, :, COL["wy_rad_s"]] = mean[j] + 0.02 * standard_sample(99)
    finding = claims.mean_wy_zero.evaluate(rep(ensemble=ensemble(faults=(7,), slices=slices)))
    assert finding.agrees is ok
    assert finding.value_text.endswith("; N = 99")
    last = float(finding.value_text.removesuffix("; N = 99").rsplit(", ", 1)[1])
    assert last == pytest.approx(z, abs=0.0501)  # the z-score, shown to 1 decimal


@pytest.mark.parametrize(
    "vx, ok", [(990.0, True), (1000.0, False), (1001.0, False), (950.1, True), (949.9, False)]
)
def test_ascent_velocity_slightly_lower(vx, ok):
    """Nominal 1000 m/s at 25 s: 'slightly lower' is below it by less than 50 m/s."""
    ens = ensemble(mean={"vX_m_s": np.full(len(T), vx)})
    finding = claims.ascent_velocity_lower.evaluate(rep(ensemble=ens))
    assert finding.agrees is ok
    assert finding.value_text.startswith(f"mean v_X(25 s) - nominal = {vx - 1000:.1f} m/s")
    assert ("by more than 'slightly'" in finding.reason) is not ok


# ---------------------------------------------------------------- exit pressure


@pytest.mark.parametrize(
    "h, ok",
    [(30e3, True), (26_999.0, False), (27_001.0, True), (32_999.0, True), (33_001.0, False)],
)
def test_exit_pressure_altitude_tolerance(h, ok):
    params = SimpleNamespace(atmosphere=SimpleNamespace(altitude_from_pressure=lambda p: h))
    finding = claims.exit_pressure_altitude.evaluate(rep(params=params, exit_pressure=1e3))
    assert finding.agrees is ok and (finding.reason == "") is ok


def test_exit_pressure_of_table_one_equals_ambient_at_13_km(paper):
    """16.3 kPa is NASA Glenn's pressure at 13.1 km (lower stratosphere); the paper's
    30 km would need the pressure there, 1.2 kPa."""
    pe = float(rj.exit_state(paper.nozzle, paper.chamber).pressure)
    h = (1.73 - math.log(pe / 22.65e3)) / 0.000157
    finding = claims.exit_pressure_altitude.evaluate(rep(params=paper, exit_pressure=pe))
    assert finding.value_text == f"p_e = 16.3 kPa equals ambient at {h / 1e3:.1f} km"
    assert h == pytest.approx(13.1e3, abs=50.0) and not finding.agrees
    assert "docs/model.md#exit-pressure" in finding.reason
    at_30 = rep(params=paper, exit_pressure=glenn_pressure(30e3))
    finding = claims.exit_pressure_altitude.evaluate(at_30)
    assert finding.agrees and finding.value_text.endswith("at 30.0 km")
