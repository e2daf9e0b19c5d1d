"""Linear pitch-plane analysis of the thrust vector control (`model._control`,
`docs/control.md#linear-analysis`).

Small angles, one plane, frozen coefficients. The plant from the gimbal angle to the
pitch attitude is theta/delta = mu_c / (s^2 - mu_alpha), with the control authority
mu_c = T l_g / I and the aerodynamic stiffness mu_alpha = q S C_N_alpha l_cp / I
(l_cp = b - x_cp > 0 when the centre of pressure lies ahead of the centre of mass: an
unstable vehicle; 0 without aerodynamics). The PD law delta = -K_p theta - K_d theta'
through the actuator lag 1 / (tau s + 1) closes the loop:

    tau s^3 + s^2 + mu_c K_d s + (mu_c K_p - mu_alpha) = 0.

Without lag, omega_n^2 = mu_c K_p - mu_alpha and zeta = mu_c K_d / (2 omega_n). The
open loop L(s) = mu_c (K_p + K_d s) / ((s^2 - mu_alpha)(tau s + 1)) gives the phase
margin 180 deg + arg L(j omega_c) at the crossover |L(j omega_c)| = 1.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

from ..ensemble._peaks import realization_peaks
from ..integrate._flight import simulate
from ..integrate._grid import TimeGrid
from ..model._air_load import air_data
from ..model._attitude import rotation_matrix
from ..model._control import PEAKS
from ..model._dynamics import mass_properties
from ..model._pole_design import control_authority
from ..model._separation import engine_state, exit_altitude
from ._stats import crossing_time


@dataclasses.dataclass(frozen=True)
class PitchPlane:
    """The linear pitch plane at one instant (module docstring).

    **Fields:** `control_authority` mu_c [s^-2], `aero_stiffness` mu_alpha [s^-2],
    `proportional_gain` K_p [-], `derivative_gain` K_d [s], `time_constant` tau [s],
    and for a sampled controller `sample_period` T [s] (0: continuous), `delay` [s]
    (0 <= delay <= T) and `rate_filter_hz` f_c [Hz] of the filter on the measured rate
    (0: none).
    """

    control_authority: float
    aero_stiffness: float
    proportional_gain: float
    derivative_gain: float
    time_constant: float = 0.0
    sample_period: float = 0.0
    delay: float = 0.0
    rate_filter_hz: float = 0.0

    def __post_init__(self):
        if self.sample_period < 0.0 or not 0.0 <= self.delay <= self.sample_period:
            raise ValueError(
                f"delay = {self.delay!r} s must lie within [0, sample_period = "
                f"{self.sample_period!r} s]: a delay needs a sampled loop"
            )

    @property
    def effective_delay(self) -> float:
        """The pure delay [s] of the frequency-domain margins: the delay plus half a
        sample period, the zero-order hold's phase lag omega T / 2."""
        return self.delay + 0.5 * self.sample_period

    @property
    def natural_frequency(self) -> float:
        """omega_n [rad/s] of the loop without lag (nan if the gains do not stabilize)."""
        square = self.control_authority * self.proportional_gain - self.aero_stiffness
        return math.sqrt(square) if square > 0.0 else math.nan

    @property
    def damping_ratio(self) -> float:
        """zeta [-] of the loop without lag."""
        return self.control_authority * self.derivative_gain / (2.0 * self.natural_frequency)

    def characteristic(self) -> np.ndarray:
        """Coefficients of tau s^3 + s^2 + mu_c K_d s + (mu_c K_p - mu_alpha)."""
        mu = self.control_authority
        constant = mu * self.proportional_gain - self.aero_stiffness
        return np.array([self.time_constant, 1.0, mu * self.derivative_gain, constant])

    def poles(self) -> np.ndarray:
        """The closed-loop poles [1/s]."""
        return np.roots(np.trim_zeros(self.characteristic(), "f"))

    @property
    def stable(self) -> bool:
        """Whether every closed-loop pole lies in the left half plane; for a sampled
        controller, whether every pole of the discrete loop lies inside the unit circle
        (`discrete_poles`)."""
        if self.sample_period > 0.0:
            return bool(self.spectral_radius() < 1.0)
        return bool(np.all(self.poles().real < 0.0))

    def discrete_poles(self) -> np.ndarray:
        """The poles z of the sampled loop, exactly: the plant x' = A x + B u (x = (theta,
        theta') with an ideal actuator, (theta, theta', delta) with the lag), its input u
        the demand u_k = -(K_p theta_k + K_d theta'_k) sampled every T and held, reaching
        the actuator `delay` D after its sample (u_(k-1) acting until then), so that
        x_(k+1) = Phi x_k + Gamma_0 u_k + Gamma_1 u_(k-1) with Phi = e^(A T),
        Gamma_0 = int_0^(T-D) e^(A s) ds B and Gamma_1 = e^(A (T-D)) int_0^D e^(A s) ds B:
        the eigenvalues of [[Phi - Gamma_0 K, Gamma_1], [-K, 0]]."""
        return np.linalg.eigvals(self.discrete_loop()[0])

    def discrete_loop(self) -> tuple[np.ndarray, np.ndarray]:
        """(M, N) of the sampled loop z_(k+1) = M z_k + N w_k, with z = (x, u_(k-1)) and,
        with the rate filter, its last output y (y_k = a y_(k-1) + (1 - a) theta'_k,
        a = exp(-2 pi f_c T), the D term reading y), and w = (attitude noise, rate noise)
        the sensors' readings' errors at the sample (`discrete_poles`)."""
        kp, kd, decay = self.proportional_gain, self.derivative_gain, self._filter_decay()
        phi, gamma_0, gamma_1 = self._hold_matrices()
        n = phi.shape[0]
        gain = np.zeros((1, n))
        gain[0, :2] = kp, kd * (1.0 - decay)  # u_k = -gain x_k (- kd decay y_(k-1))
        noise_gain = np.array([[kp, kd * (1.0 - decay)]])
        loop = np.block([[phi - gamma_0 @ gain, gamma_1], [-gain, np.zeros((1, 1))]])
        noise = np.vstack([-gamma_0 @ noise_gain, -noise_gain])
        if not self.rate_filter_hz:
            return loop, noise
        rate_row = np.zeros((1, n + 1))
        rate_row[0, 1] = 1.0 - decay
        through_filter = np.vstack([-gamma_0 * kd * decay, [[-kd * decay]]])
        loop = np.vstack([np.hstack([loop, through_filter]), np.hstack([rate_row, [[decay]]])])
        return loop, np.vstack([noise, [[0.0, 1.0 - decay]]])

    def _filter_decay(self) -> float:
        """a = exp(-2 pi f_c T) of the rate filter; 0 without one."""
        if not self.rate_filter_hz:
            return 0.0
        return math.exp(-2.0 * math.pi * self.rate_filter_hz * self.sample_period)

    def _hold_matrices(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(Phi, Gamma_0, Gamma_1) of the plant over one sample period (`discrete_poles`)."""
        a, b = self._plant()
        phi, _ = _exact_hold(a, b, self.sample_period)
        before_end, gamma_0 = _exact_hold(a, b, self.sample_period - self.delay)
        return phi, gamma_0, before_end @ _exact_hold(a, b, self.delay)[1]

    def spectral_radius(self) -> float:
        """max |z| of `discrete_poles` (below 1: stable)."""
        return float(np.max(np.abs(self.discrete_poles())))

    def _plant(self) -> tuple[np.ndarray, np.ndarray]:
        """(A, B) of the pitch plane from the demanded sine to theta."""
        mu, stiffness, tau = self.control_authority, self.aero_stiffness, self.time_constant
        if tau > 0.0:
            a = np.array([[0.0, 1.0, 0.0], [stiffness, 0.0, mu], [0.0, 0.0, -1.0 / tau]])
            return a, np.array([[0.0], [0.0], [1.0 / tau]])
        return np.array([[0.0, 1.0], [stiffness, 0.0]]), np.array([[0.0], [mu]])

    def broken_bounds(self) -> tuple[str, ...]:
        """The stability conditions the loop breaks, one sentence each; empty when it is
        stable. For tau s^3 + s^2 + a_1 s + a_0 (`characteristic`; a_1 = mu_c K_d,
        a_0 = mu_c K_p - mu_alpha), Routh-Hurwitz: a_0 > 0 (K_p above mu_alpha / mu_c),
        a_1 > 0 (K_d > 0) and, with a lag, a_1 > tau a_0 (tau below
        a_1 / a_0 = 2 zeta / omega_n)."""
        mu, tau = self.control_authority, self.time_constant
        if mu <= 0.0:
            return (f"there is no control authority: mu_c = {mu:.4g} s^-2 must be above 0",)
        a1 = mu * self.derivative_gain
        a0 = mu * self.proportional_gain - self.aero_stiffness
        broken = []
        if a0 <= 0.0:
            floor = self.aero_stiffness / mu
            broken.append(
                f"K_p = {self.proportional_gain:.4g} must be above mu_alpha / mu_c = {floor:.4g}"
            )
        if a1 <= 0.0:
            broken.append(f"K_d = {self.derivative_gain:.4g} s must be above 0")
        if tau > 0.0 and a0 > 0.0 and a1 > 0.0 and a1 <= tau * a0:
            broken.append(
                f"the actuator lag tau = {tau:.4g} s must be below "
                f"2 zeta / omega_n = {a1 / a0:.4g} s"
            )
        if self.sample_period > 0.0 and not broken and not self.stable:
            broken.append(
                f"the sampled loop ({1.0 / self.sample_period:.4g} Hz, delay "
                f"{self.delay:.4g} s) has a discrete pole at |z| = {self.spectral_radius():.4g}: "
                "it must lie inside the unit circle (sample faster, or lower the gains)"
            )
        return tuple(broken)

    def open_loop(self, omega) -> np.ndarray:
        """L(j omega), with the `effective_delay` e^(-j omega tau_d) of a sampled
        controller."""
        s = 1j * np.asarray(omega, dtype=float)
        rate = (
            s if not self.rate_filter_hz else s / (1.0 + s / (2.0 * math.pi * self.rate_filter_hz))
        )
        numerator = self.control_authority * (self.proportional_gain + self.derivative_gain * rate)
        loop = numerator / ((s * s - self.aero_stiffness) * (self.time_constant * s + 1.0))
        if self.effective_delay > 0.0:
            loop = loop * np.exp(-s * self.effective_delay)
        return loop

    def crossover(self) -> float:
        """omega_c [rad/s], the highest frequency where |L(j omega)| = 1."""
        grid = np.geomspace(1e-4, 1e5, 20_001)
        above = np.abs(self.open_loop(grid)) >= 1.0
        if not above.any():
            return math.nan
        last = int(np.nonzero(above)[0][-1])
        high = grid[min(last + 1, grid.size - 1)]
        return _bisect(lambda w: abs(self.open_loop(w)) >= 1.0, grid[last], high)

    def phase_margin_deg(self) -> float:
        """180 + arg L(j omega_c) [deg], arg taken continuously from -180 deg."""
        omega = self.crossover()
        if math.isnan(omega):
            return math.nan
        # arg L = arg(K_p + K_d s) - arg(s^2 - mu_alpha) - arg(tau s + 1); on the
        # imaginary axis s^2 - mu_alpha = -(omega^2 + mu_alpha), of arg 180 deg or 0
        lead, lag, delayed = self._phases(omega)
        plant = 180.0 if omega**2 + self.aero_stiffness > 0.0 else 0.0
        return 180.0 + lead - lag - plant - delayed

    def _phases(self, omega) -> tuple[float, float, float]:
        """(arg(K_p + K_d s), arg(tau s + 1), omega tau_d) [deg] at s = j omega."""
        if self.rate_filter_hz:  # K_p + K_d s / (1 + s / (2 pi f_c))
            rate = 1j * omega / (1.0 + 1j * omega / (2.0 * math.pi * self.rate_filter_hz))
            lead = math.degrees(np.angle(self.proportional_gain + self.derivative_gain * rate))
        else:
            lead = math.degrees(math.atan2(self.derivative_gain * omega, self.proportional_gain))
        lag = math.degrees(math.atan(self.time_constant * omega))
        return lead, lag, math.degrees(omega * self.effective_delay)

    def _phase_above_plant(self, omega) -> float:
        """arg L + arg(s^2 - mu_alpha) [deg] at s = j omega."""
        lead, lag, delayed = self._phases(omega)
        return lead - lag - delayed

    def delay_margin_s(self) -> float:
        """The further pure delay [s] the loop tolerates: the phase margin [rad] over the
        crossover frequency (nan without a crossover)."""
        return math.radians(self.phase_margin_deg()) / self.crossover()

    def gain_margins(self) -> tuple[float, float]:
        """(low, high): the factors on the loop gain at which the loop loses stability.
        Low: mu_alpha / (mu_c K_p) for a statically unstable airframe (at omega -> 0 the
        phase is -180 deg and |L| = mu_c K_p / mu_alpha; `inf` for K_p = 0), else 0.
        High: 1 / |L| where the phase first falls through -180 deg above 0 (the lag and
        the delay), `inf` if it never does."""
        low = 0.0
        if self.aero_stiffness > 0.0:
            loop_gain = self.control_authority * self.proportional_gain
            low = self.aero_stiffness / loop_gain if loop_gain > 0.0 else math.inf
        omega = self._phase_crossover()
        if math.isnan(omega):
            return low, math.inf
        return low, float(1.0 / abs(self.open_loop(omega)))

    def _phase_crossover(self) -> float:
        """The lowest omega [rad/s] above 0 (above sqrt(-mu_alpha) for a stable airframe,
        where the plant's phase is -180 deg) at which the phase falls through -180 deg;
        nan if none below 1e5 rad/s."""
        start = math.sqrt(max(-self.aero_stiffness, 0.0)) * 1.0001 + 1e-6
        grid = np.geomspace(start, 1e5, 20_001)
        phase = np.array([self._phase_above_plant(w) for w in grid])
        falls = np.flatnonzero((phase[:-1] > 0.0) & (phase[1:] <= 0.0))
        if not falls.size:
            return math.nan
        low, high = grid[falls[0]], grid[falls[0] + 1]
        return _bisect(lambda w: self._phase_above_plant(w) > 0.0, low, high)


def _bisect(below, low: float, high: float) -> float:
    """The frequency [rad/s] between `low` and `high` where the predicate `below` (true
    at `low`, false at `high`) changes, by 100 bisections on a log scale."""
    for _ in range(100):
        middle = math.sqrt(low * high)
        if below(middle):
            low = middle
        else:
            high = middle
    return math.sqrt(low * high)


def cone_angle(angles) -> float:
    """The cone angle [rad] theta = asin sqrt(sin^2 delta_1 + sin^2 delta_2) of the gimbal
    angles `angles` (2,) [rad] (`model._control`)."""
    return math.asin(math.sqrt(float(np.sum(np.sin(angles) ** 2))))


def _exact_hold(a, b, h) -> tuple[np.ndarray, np.ndarray]:
    """(e^(A h), int_0^h e^(A s) ds B) from one matrix exponential of [[A, B], [0, 0]] h."""
    n = a.shape[0]
    block = np.zeros((n + 1, n + 1))
    block[:n, :n], block[:n, n:] = a * h, b * h
    exponential = np.asarray(jax.scipy.linalg.expm(jnp.asarray(block)))
    return exponential[:n, :n], exponential[:n, n:]


def aero_stiffness(params, t: float, state) -> float:
    """mu_alpha = q S C_N_alpha (b - x_cp) / I [s^-2] at time `t` in `state` (0 without
    aerodynamics)."""
    if params.aero is None:
        return 0.0
    data = air_data(state, rotation_matrix(state.euler), params)
    cn_alpha, x_cp = params.aero.coefficients(data.mach, params.vehicle)
    arm = float(params.vehicle.cg_from_apex - x_cp)
    moment = float(data.dynamic_pressure) * float(params.vehicle.drag_area) * float(cn_alpha)
    inertia = float(mass_properties(t, params, engine_state(params)).pitch_inertia)
    return moment * arm / inertia


def loop_warnings(plane: PitchPlane, instant: str) -> list[str]:
    """One line per stability condition `plane` breaks (`PitchPlane.broken_bounds`),
    naming the `instant` (e.g. "at lift-off")."""
    return [
        f"the attitude loop is unstable {instant} (linear pitch plane): {bound}"
        for bound in plane.broken_bounds()
    ]


def pitch_plane(params, t: float = 0.0, state=None) -> PitchPlane:
    """The `PitchPlane` of `params` (with a `control`) at time `t` in `state` (default:
    on the pad at rest)."""
    altitude = 0.0 if state is None else float(state.position[0])
    stiffness = 0.0 if state is None else aero_stiffness(params, t, state)
    control = params.control
    period = 0.0 if control.rate_hz is None else 1.0 / float(control.rate_hz)
    return PitchPlane(
        control_authority=control_authority(params, t, altitude),
        aero_stiffness=stiffness,
        proportional_gain=float(control.proportional_gain),
        derivative_gain=float(control.derivative_gain),
        time_constant=float(control.actuator_time_constant),
        sample_period=period,
        delay=0.0 if control.delay_s is None else float(control.delay_s),
        rate_filter_hz=0.0 if control.rate_filter_hz is None else float(control.rate_filter_hz),
    )


def static_trim(params) -> np.ndarray | None:
    """(delta_1, delta_2) [rad] that the gimbal holds in steady state against the static
    sources alone (`Vehicle.thrust_misalignment`, `Vehicle.cg_offset`;
    `docs/control.md#static-sources`), without drag and aerodynamics: no moment is left
    when the thrust line passes through the centre of mass, so its direction cosines
    sin delta + m equal d / sqrt(l_g^2 + |d|^2). `None` without a static source."""
    vehicle = params.vehicle
    misalignment, offset = vehicle.thrust_misalignment, vehicle.cg_offset
    if misalignment is None and offset is None:
        return None
    through_cg = np.zeros(2)
    if offset is not None:
        d = np.asarray(offset, dtype=float)
        lever = float(params.control.lever(vehicle))
        through_cg = d / math.sqrt(lever**2 + float(d @ d))
    m = np.zeros(2) if misalignment is None else np.asarray(misalignment, dtype=float)
    return np.arcsin(through_cg - m)


def trim_warnings(params) -> list[str]:
    """A line when the `static_trim` needs more than the gimbal's angle limit (per axis,
    or its cone angle with `limit_shape = "conical"`)."""
    trim = static_trim(params)
    if trim is None:
        return []
    limit = math.radians(float(params.control.max_angle_deg))
    if params.control.limit_shape == "conical":
        needed = cone_angle(trim)
    else:
        needed = float(np.max(np.abs(trim)))
    if needed < limit:
        return []
    return [
        f"the static sources (thrust misalignment, centre-of-mass offset) need a gimbal "
        f"trim of {math.degrees(needed):.4g} deg, beyond control.max_angle_deg = "
        f"{math.degrees(limit):.4g}: the attitude cannot be held"
    ]


def reference_flight(params, dt: float = 0.01):
    """The deterministic flight without side loads over the burn, every step of about `dt`
    saved (the burn time in whole steps, at least 2): the flight `side_load_end` and
    `burnout` read."""
    burn_time = float(params.flight.burn_time)
    steps = max(2, round(burn_time / dt))
    return simulate(params, TimeGrid(dt=burn_time / steps, t_final=burn_time, save_every=1))


def side_load_end(params, dt: float = 0.01, trajectory=None) -> tuple[float, object] | None:
    """(time [s], state) where the deterministic flight without side loads crosses the
    altitude at which the mean separation line leaves the nozzle (the end of the side
    loads), flown with step `dt` (or read from `trajectory`, a `reference_flight`);
    `None` if it does not within the burn."""
    trajectory = reference_flight(params, dt) if trajectory is None else trajectory
    altitude = np.asarray(trajectory.state.position[:, 0])
    t_end = crossing_time(np.asarray(trajectory.t), altitude, float(exit_altitude(params)))
    if t_end is None:
        return None
    index = min(int(np.searchsorted(np.asarray(trajectory.t), t_end)), len(altitude) - 1)
    state = jax.tree_util.tree_map(lambda leaf: leaf[index], trajectory.state)
    return float(np.asarray(trajectory.t)[index]), state


def burnout(params, dt: float = 0.01, trajectory=None) -> tuple[float, object]:
    """(time [s], state) at the start of the burn's last step of the deterministic flight
    without side loads, flown with step `dt` (or read from `trajectory`, a
    `reference_flight`): at the burn time itself the thrust, and so the control
    authority, is already 0."""
    trajectory = reference_flight(params, dt) if trajectory is None else trajectory
    state = jax.tree_util.tree_map(lambda leaf: leaf[-2], trajectory.state)
    return float(np.asarray(trajectory.t)[-2]), state


def flight_gimbal_peaks(observers: tuple, accumulators: tuple) -> dict:
    """The gimbal peaks of one flight flown by `simulate_observed` with the `observers`
    of `ensemble._peaks.peak_observers` (the control on): the largest angle and rate over
    both axes and every RK4 step, in degrees, the time at a limit [s] (each step at one
    counts dt), and the largest cone angle and resultant rate: the summary keys of
    `rocket-jax simulate`."""
    peaks = dict(
        zip(
            PEAKS,
            np.asarray(realization_peaks(observers, accumulators, jnp.float64)).tolist(),
            strict=True,
        )
    )
    return {
        "gimbal_angle_max_deg": float(np.degrees(peaks["gimbal_angle_peak_rad"])),
        "gimbal_rate_max_deg_s": float(np.degrees(peaks["gimbal_rate_peak_rad_s"])),
        "gimbal_time_at_limit_s": peaks["gimbal_time_at_limit_s"],
        "gimbal_cone_angle_max_deg": float(np.degrees(peaks["gimbal_cone_angle_peak_rad"])),
        "gimbal_rate_resultant_max_deg_s": float(
            np.degrees(peaks["gimbal_rate_resultant_peak_rad_s"])
        ),
    }
