"""The paper's quantitative statements (Sec. IV-V), each checked against a reproduction.

Every `Claim` holds the paper's wording, its acceptance in words (from the named
constants below) and `evaluate(rep) -> Finding`: our value as text, whether it agrees
and why (or a note). `rep` is a `Reproduction`, never its files: a claim reads only the
fields it names, and the statistics of `analysis._paper` (`slice_statistics`). `CLAIMS`
lists them in the order of `REPORT.md`, which `io` renders. Claims that use ensemble
statistics say how many realizations those hold (`N = n_used`: the requested n less
those left out for a numerical fault).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from ..model._separation import exit_ambient_pressure, separation_state
from ._paper import Reproduction, slice_statistics
from ._stats import equal_variance_pvalue, mean_z_scores

END_TIME_RANGE_S = (10.0, 13.0)
"""[s] Side loads end at about 11 s (Fig. 11b): accepted in [10, 13] s."""
EXIT_ALTITUDE_M = 3850.0
EXIT_ALTITUDE_TOL_M = 100.0
"""[m] The shock leaves the nozzle at about 3.85 km: accepted within (strictly) 100 m."""
NPR_PAPER = 70.0
NPR_TOL = 3.0
"""NPR = P0/pa at sea level about 70: accepted within (strictly) 3."""
MEAN_AMPLITUDE_RANGE_N = (300.0, 3000.0)
THRUST_RANGE_N = (1e4, 1e6)
"""[N] O(10^3 N) side loads and O(10^4-10^5 N) thrust: open intervals."""
DROP_PAPER = 0.39
DROP_TOL = 0.06
"""Pi - Pa drops by roughly 39 % over the side-load period: within (strictly) 6 points."""
GROWTH_PAPER = 0.18
GROWTH_TOL = 0.03
"""R at the shock grows by only 18 %: within (strictly) 3 points."""
LATERAL_STD_RANGE_M = (0.3e3, 2e4)
"""[m] Lateral displacement of order 1 km to 'several kilometres': std Y at 25 s in the
open interval (0.3, 20) km."""
DRIFT_RATIO_RANGE = (1e-3, 3e-2)
"""eta(T_f)/X(T_f) = O(10^-2 - 10^-3): std Y / X at 25 s in [1e-3, 3e-2]."""
ROLL_RATE_MAX_RAD_S = 0.0
"""[rad/s] The roll rate stays zero: exactly (max |w_x| <= 0)."""
GAUSSIAN_FRACTION = 0.8
"""At least this fraction of the Anderson-Darling tests accept normality at 5 %."""
SLOPE_RANGE = (1.5, 2.5)
FIT_AFTER_END_S = 1.0
"""log var(v_Y) against log X, fitted for t > end of the side loads + 1 s: slope in
[1.5, 2.5] is 'approximately quadratic'."""
F_TEST_MIN_P = 0.01
"""No preference between y and z: two-sided F-test p-value above (strictly) 0.01."""
MEAN_Z_MAX = 3.5
"""Mean w_y tends to zero: |mean / standard error| below (strictly) 3.5 at every slice."""
SLIGHT_FRACTION = 0.05
"""'Slightly lower' ascent velocity: mean v_X(25 s) below nominal by less than 5 %."""
EXIT_PRESSURE_ALTITUDE_M = 30e3
EXIT_PRESSURE_ALTITUDE_TOL_M = 3e3
"""[m] The isentropic exit pressure equals ambient at about 30 km: within (strictly) 3 km."""
FALLBACK_END_TIME_S = 11.0
"""[s] End of the side loads used where the flight never reaches it."""
NORMALITY_VARIABLES = ("Y_m", "Z_m", "vY_m_s", "vZ_m_s", "wy_rad_s", "wz_rad_s")
"""The state columns of the normality claim (`slice_statistics`' Anderson-Darling tests)."""


@dataclasses.dataclass(frozen=True)
class Finding:
    """Our side of one claim: `value_text`, whether it `agrees`, and a `reason` or note."""

    value_text: str
    agrees: bool
    reason: str = ""


@dataclasses.dataclass(frozen=True)
class Claim:
    """One quantitative statement of the paper.

    **Fields:** `key` (identifier), `statement` (the paper's wording), `tolerance` (the
    acceptance, in words), `ensemble` (whether it uses ensemble statistics), `evaluate`
    (`rep -> Finding`).
    """

    key: str
    statement: str
    tolerance: str
    ensemble: bool
    evaluate: Callable[[Reproduction], Finding]

    def __call__(self, rep: Reproduction) -> Finding:
        return self.evaluate(rep)


_REGISTRY: list[Claim] = []


def _claim(key: str, statement: str, tolerance: str, *, ensemble: bool = False):
    def register(evaluate):
        claim = Claim(key, statement, tolerance, ensemble, evaluate)
        _REGISTRY.append(claim)
        return claim

    return register


def n_used(ens) -> int:
    """Realizations each ensemble statistic holds: n less those left out."""
    return int(ens.n - ens.n_faulty)


def _with_n(text: str, ens) -> str:
    return f"{text}; N = {n_used(ens)}"


def _end_time(rep) -> float:
    return rep.side_load_end_time or FALLBACK_END_TIME_S


@dataclasses.dataclass(frozen=True)
class SeparationSpan:
    """The mean separation line at sea level and where it reaches the nozzle exit.

    **Fields:** ambient pressure P_a [Pa], upstream pressure P_i [Pa] and nozzle radius R
    [m] at the start (sea level) and at the end (the line at the exit).
    """

    ambient_start: float
    upstream_start: float
    radius_start: float
    ambient_end: float
    upstream_end: float
    radius_end: float

    @property
    def drop(self) -> float:
        """Relative drop of P_a - P_i over the side-load period."""
        return 1 - (self.ambient_end - self.upstream_end) / (
            self.ambient_start - self.upstream_start
        )

    @property
    def growth(self) -> float:
        """Relative growth of R over the side-load period."""
        return self.radius_end / self.radius_start - 1


def separation_span(params) -> SeparationSpan:
    """`SeparationSpan` of `params` (Eq. 49 at sea level and at the exit pressure)."""
    pa0 = float(params.atmosphere.pressure(0.0))
    start = separation_state(pa0, params)
    pa_end = float(exit_ambient_pressure(params))
    end = separation_state(pa_end, params)
    return SeparationSpan(
        pa0,
        float(start.upstream_pressure),
        float(start.radius),
        pa_end,
        float(end.upstream_pressure),
        float(end.radius),
    )


@_claim(
    "side_load_end_time",
    "Side loads end at about 11 s (Fig. 11b)",
    f"{END_TIME_RANGE_S[0]:g} s <= end <= {END_TIME_RANGE_S[1]:g} s",
)
def side_load_end_time(rep: Reproduction) -> Finding:
    end_t = rep.side_load_end_time
    low, high = END_TIME_RANGE_S
    return Finding(
        f"{end_t:.2f} s" if end_t is not None else "not reached",
        end_t is not None and low <= end_t <= high,
        "c = 1.096 calibrated to the published figures "
        "(docs/model.md#separation-criterion); the stated c = 0.85 (`--preset literal`) "
        "ends them at about 8 s",
    )


@_claim(
    "shock_exit_altitude",
    "The shock leaves the nozzle at about 3.85 km",
    f"|altitude - {EXIT_ALTITUDE_M:g} m| < {EXIT_ALTITUDE_TOL_M:g} m",
)
def shock_exit_altitude(rep: Reproduction) -> Finding:
    end_h = rep.side_load_end_altitude
    return Finding(
        f"{end_h / 1e3:.3f} km",
        abs(end_h - EXIT_ALTITUDE_M) < EXIT_ALTITUDE_TOL_M,
        "same calibration" if rep.preset == "paper" else "literal c = 0.85",
    )


@_claim(
    "npr_sea_level",
    "NPR = P0/pa at sea level is about 70",
    f"|NPR - {NPR_PAPER:g}| < {NPR_TOL:g}",
)
def npr_sea_level(rep: Reproduction) -> Finding:
    params = rep.params
    npr = float(params.chamber.pressure / params.atmosphere.pressure(0.0))
    return Finding(f"{npr:.1f}", abs(npr - NPR_PAPER) < NPR_TOL)


@_claim(
    "load_and_thrust_scale",
    "Side loads O(10^3 N), thrust O(10^4-10^5 N)",
    f"{MEAN_AMPLITUDE_RANGE_N[0]:g} N < <A> < {MEAN_AMPLITUDE_RANGE_N[1]:g} N and "
    f"{THRUST_RANGE_N[0]:g} N < thrust < {THRUST_RANGE_N[1]:g} N",
)
def load_and_thrust_scale(rep: Reproduction) -> Finding:
    thrust = rep.thrust_sea_level
    sigma = rep.sigma_liftoff
    mean_amplitude = sigma * np.sqrt(np.pi / 2)  # Rayleigh mean
    return Finding(
        f"sigma {sigma:.0f} N, <A> {mean_amplitude:.0f} N at lift-off; "
        f"thrust {thrust / 1e3:.1f} kN",
        bool(
            MEAN_AMPLITUDE_RANGE_N[0] < mean_amplitude < MEAN_AMPLITUDE_RANGE_N[1]
            and THRUST_RANGE_N[0] < thrust < THRUST_RANGE_N[1]
        ),
    )


@_claim(
    "pressure_difference_drop",
    "Over the side-load period Pi - Pa drops by roughly 39 %",
    f"|drop - {DROP_PAPER:g}| < {DROP_TOL:g}",
)
def pressure_difference_drop(rep: Reproduction) -> Finding:
    drop = separation_span(rep.params).drop
    return Finding(
        f"{100 * drop:.0f} %",
        abs(drop - DROP_PAPER) < DROP_TOL,
        "the Eq. 49 closure with Table I; no free parameter left to tune",
    )


@_claim(
    "radius_growth",
    "... while the nozzle radius R at the shock increases by only 18 %",
    f"|growth - {GROWTH_PAPER:g}| < {GROWTH_TOL:g}",
)
def radius_growth(rep: Reproduction) -> Finding:
    span = separation_span(rep.params)
    growth = span.growth
    return Finding(
        f"{100 * growth:.0f} % ({span.radius_start:.3f} m to {span.radius_end:.3f} m)",
        abs(growth - GROWTH_PAPER) < GROWTH_TOL,
        "R ends at the exit radius 0.25 m, so 18 % needs R = 0.212 m at sea level; "
        "Eq. 49 with Table I gives 0.203 m (docs/model.md)",
    )


@_claim(
    "lateral_displacement",
    "Lateral displacements of order 1 km over 25 s (one realization, Fig. 8); "
    "'several kilometres' (Sec. V)",
    f"{LATERAL_STD_RANGE_M[0]:g} m < std Y(25 s) < {LATERAL_STD_RANGE_M[1]:g} m",
    ensemble=True,
)
def lateral_displacement(rep: Reproduction) -> Finding:
    ens = rep.ensemble
    y, z = ens.variable("Y_m"), ens.variable("Z_m")
    one_y = float(np.asarray(ens.kept.state.position[0, -1, 1]))
    one_z = float(np.asarray(ens.kept.state.position[0, -1, 2]))
    one = int(ens.kept_indices[0])
    label = f"realization {one}" + (" (left out)" if one in ens.faults.indices else "")
    std_y, std_z = ens.moments.std[-1, y], ens.moments.std[-1, z]
    return Finding(
        _with_n(
            f"{label}: |(Y, Z)| = "
            f"{np.hypot(one_y, one_z) / 1e3:.2f} km; ensemble std "
            f"Y {std_y / 1e3:.2f} km, Z {std_z / 1e3:.2f} km at 25 s",
            ens,
        ),
        bool(LATERAL_STD_RANGE_M[0] < std_y < LATERAL_STD_RANGE_M[1]),
        f"{rep.temporal_name} side loads at dt = {rep.dt * 1e3:g} ms (the spread depends "
        "on the time model, see extra_dt_study.png)",
    )


@_claim(
    "drift_scale",
    "Scale eta(T_f)/X(T_f) = O(10^-2 - 10^-3)",
    f"{DRIFT_RATIO_RANGE[0]:g} <= std Y / X at 25 s <= {DRIFT_RATIO_RANGE[1]:g}",
    ensemble=True,
)
def drift_scale(rep: Reproduction) -> Finding:
    ens = rep.ensemble
    x_final = float(np.asarray(rep.deterministic.state.position[-1, 0]))
    ratio = ens.moments.std[-1, ens.variable("Y_m")] / x_final
    low, high = DRIFT_RATIO_RANGE
    return Finding(
        _with_n(f"std Y / X at 25 s = {ratio:.2e}", ens),
        bool(low <= ratio <= high),
        "the estimate |F_s|/(rho_e v_e^2 A_e) counts the side load only; here most of the "
        "drift comes after it, from the full thrust along the tilted axis"
        if ratio > high
        else "",
    )


@_claim(
    "roll_rate_zero",
    "The roll rate stays zero",
    f"max |w_x| <= {ROLL_RATE_MAX_RAD_S:g} rad/s",
    ensemble=True,
)
def roll_rate_zero(rep: Reproduction) -> Finding:
    ens = rep.ensemble
    wx = ens.variable("wx_rad_s")
    roll = float(
        max(np.max(np.abs(ens.moments.min[:, wx])), np.max(np.abs(ens.moments.max[:, wx])))
    )
    return Finding(
        _with_n(f"max |w_x| = {roll:g} rad/s", ens),
        roll <= ROLL_RATE_MAX_RAD_S,
        "Eq. 23 has no forcing",
    )


@_claim(
    "gaussian_slices",
    "y, z, vy, vz, w_y, w_z are Gaussian at 1, 2.5, 7, 15, 25 s (Anderson-Darling)",
    f"at least {GAUSSIAN_FRACTION:.0%} of the tests accept normality at 5 %",
    ensemble=True,
)
def gaussian_slices(rep: Reproduction) -> Finding:
    ens = rep.ensemble
    accepted = sum(
        bool(test.normal_at_5pct)
        for name in NORMALITY_VARIABLES
        for test in slice_statistics(ens, name).normality
    )
    total = len(NORMALITY_VARIABLES) * len(ens.slices.times)
    return Finding(
        f"{accepted} of {total} accepted at 5 % (N = {n_used(ens)})",
        accepted >= GAUSSIAN_FRACTION * total,
        "a test at 5 % rejects 1 in 20 true normals by chance",
    )


@_claim(
    "wy_variance_peak",
    "Variance of w_y grows while the shock is inside, then decays",
    "std w_y at the second saved time and at 25 s below its peak",
    ensemble=True,
)
def wy_variance_peak(rep: Reproduction) -> Finding:
    ens = rep.ensemble
    wy = ens.variable("wy_rad_s")
    std = ens.moments.std[:, wy]
    i_end = int(np.argmin(np.abs(ens.moments.t - _end_time(rep))))
    peak = int(np.argmax(std))
    return Finding(
        _with_n(
            f"std w_y peaks at {ens.moments.t[peak]:.1f} s ({std[peak]:.3f} rad/s); "
            f"{std[i_end]:.3f} at the end of the side loads, {std[-1]:.3f} at 25 s",
            ens,
        ),
        bool(std[-1] < std[peak] and std[1] < std[peak]),
        "jet damping makes the rates mean-reverting once the load stops",
    )


@_claim(
    "lateral_velocity_quadratic",
    "Lateral velocity variance grows at an approximately quadratic rate with altitude",
    f"{SLOPE_RANGE[0]:g} <= d log var(v_Y) / d log X <= {SLOPE_RANGE[1]:g} "
    f"for t > end + {FIT_AFTER_END_S:g} s",
    ensemble=True,
)
def lateral_velocity_quadratic(rep: Reproduction) -> Finding:
    ens = rep.ensemble
    vy = ens.variable("vY_m_s")
    after = ens.moments.t > _end_time(rep) + FIT_AFTER_END_S
    altitude = np.asarray(rep.deterministic.state.position[:, 0])[: len(ens.moments.t)]
    slope = np.polyfit(np.log(altitude[after]), np.log(ens.moments.std[after, vy] ** 2), 1)[0]
    return Finding(
        _with_n(f"var(v_Y) ~ altitude^{slope:.2f} after the side loads", ens),
        bool(SLOPE_RANGE[0] <= slope <= SLOPE_RANGE[1]),
        "fit of log var(v_Y) against log X for t > end + 1 s",
    )


@_claim(
    "no_axis_preference",
    "No preference between y and z",
    f"F-test of var Y = var Z at 25 s: p > {F_TEST_MIN_P:g}",
    ensemble=True,
)
def no_axis_preference(rep: Reproduction) -> Finding:
    ens = rep.ensemble
    fy = ens.slices.states[-1, :, ens.variable("Y_m")]
    fz = ens.slices.states[-1, :, ens.variable("Z_m")]
    f_ratio, p = equal_variance_pvalue(fy, fz)
    return Finding(
        _with_n(f"var Y / var Z at 25 s = {f_ratio:.3f} (F-test p = {p:.2f})", ens),
        p > F_TEST_MIN_P,
    )


@_claim(
    "mean_wy_zero",
    "Mean w_y tends to the no-side-load history (zero)",
    f"|mean / standard error| < {MEAN_Z_MAX:g} at every slice",
    ensemble=True,
)
def mean_wy_zero(rep: Reproduction) -> Finding:
    ens = rep.ensemble
    wy = slice_statistics(ens, "wy_rad_s")
    z_scores = mean_z_scores(wy.mean, wy.std, n_used(ens), 0.0)
    return Finding(
        _with_n("mean/SE at the slices: " + ", ".join(f"{v:+.1f}" for v in z_scores), ens),
        all(abs(v) < MEAN_Z_MAX for v in z_scores),
    )


@_claim(
    "ascent_velocity_lower",
    "The vertical ascent velocity is slightly lower with side loads (Fig. 9a)",
    f"0 < nominal - mean v_X(25 s) < {SLIGHT_FRACTION:.0%} of nominal",
    ensemble=True,
)
def ascent_velocity_lower(rep: Reproduction) -> Finding:
    ens = rep.ensemble
    vx_nominal = float(np.asarray(rep.deterministic.state.velocity[-1, 0]))
    dvx = ens.moments.mean[-1, ens.variable("vX_m_s")] - vx_nominal
    slight = bool(dvx < 0 and abs(dvx) < SLIGHT_FRACTION * vx_nominal)
    return Finding(
        _with_n(f"mean v_X(25 s) - nominal = {dvx:.1f} m/s ({100 * dvx / vx_nominal:+.1f} %)", ens),
        slight,
        "lower, as momentum goes into the lateral directions"
        + ("" if slight else "; by more than 'slightly': the tilt that drives the lateral drift"),
    )


@_claim(
    "exit_pressure_altitude",
    "The isentropic exit pressure stays below ambient up to about 30 km (Fig. 7)",
    f"|altitude where p_e = ambient - {EXIT_PRESSURE_ALTITUDE_M:g} m| < "
    f"{EXIT_PRESSURE_ALTITUDE_TOL_M:g} m",
)
def exit_pressure_altitude(rep: Reproduction) -> Finding:
    pe = rep.exit_pressure
    h_equal = float(rep.params.atmosphere.altitude_from_pressure(pe))
    agrees = abs(h_equal - EXIT_PRESSURE_ALTITUDE_M) < EXIT_PRESSURE_ALTITUDE_TOL_M
    return Finding(
        f"p_e = {pe / 1e3:.1f} kPa equals ambient at {h_equal / 1e3:.1f} km",
        agrees,
        ""
        if agrees
        else "Table I (area ratio 25, gamma 1.34) gives 16.3 kPa; no reading of Table I "
        "reconciles it (docs/model.md#exit-pressure); reported, not tuned",
    )


CLAIMS: tuple[Claim, ...] = tuple(_REGISTRY)
"""The paper's claims in the order of `REPORT.md`."""


def evaluate_all(rep: Reproduction) -> list[tuple[Claim, Finding]]:
    """Every claim of `CLAIMS` with its `Finding` for `rep`."""
    return [(claim, claim.evaluate(rep)) for claim in CLAIMS]
