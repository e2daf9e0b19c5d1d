"""Ideal-gas dynamics of the nozzle: isentropic flow, oblique shocks, exit state, thrust.

Pure functions of arrays (jit-, vmap- and grad-safe). The two inversions that have no
closed form, the supersonic branch of the area-Mach relation and the detachment Mach
number, are solved by bisection on a fixed bracket with `optimistix.root_find` and
differentiated by the implicit function theorem (`increasing_root`). The weak
oblique-shock angle of the theta-beta-M relation (Eq. 50) has a closed form (the
trigonometric solution of the cubic in tan(beta)) and needs no iteration.
"""

from __future__ import annotations

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import optimistix as optx
from jaxtyping import ArrayLike, Float

Scalar = Float[ArrayLike, ""]

MACH_UPPER = 200.0  # upper end of every Mach bracket; area ratios up to ~1e10 (gamma 1.34)


def stagnation_temperature_ratio(mach: Scalar, gamma: Scalar) -> jax.Array:
    """T_0 / T = 1 + (gamma - 1)/2 M^2."""
    return 1.0 + 0.5 * (gamma - 1.0) * mach**2


def stagnation_pressure_ratio(mach: Scalar, gamma: Scalar) -> jax.Array:
    """P_0 / P = (T_0 / T)^(gamma / (gamma - 1)), the g(M_i) of Eq. 49."""
    return stagnation_temperature_ratio(mach, gamma) ** (gamma / (gamma - 1.0))


def log_area_ratio(mach: Scalar, gamma: Scalar) -> jax.Array:
    """log(A / A*) of quasi-one-dimensional isentropic flow (overflow-free)."""
    exponent = (gamma + 1.0) / (2.0 * (gamma - 1.0))
    inner = 2.0 / (gamma + 1.0) * stagnation_temperature_ratio(mach, gamma)
    return exponent * jnp.log(inner) - jnp.log(mach)


def area_ratio(mach: Scalar, gamma: Scalar) -> jax.Array:
    """A / A* = (1/M) [2/(gamma+1) (1 + (gamma-1)/2 M^2)]^((gamma+1)/(2(gamma-1)))."""
    return jnp.exp(log_area_ratio(mach, gamma))


def _solver_tolerance(dtype) -> float:
    return 1.0e3 * float(jnp.finfo(dtype).eps)


def increasing_root(fn, lower, upper, args):
    """Root y of an increasing scalar function `fn(y, args)` on [`lower`, `upper`]:
    bisection, differentiable in `args` (forward and reverse mode) by the implicit
    function theorem, dy = -(df/dargs . dargs) / (df/dy)."""
    dtype = jnp.result_type(float)
    lower = jax.lax.stop_gradient(jnp.asarray(lower, dtype))
    upper = jax.lax.stop_gradient(jnp.asarray(upper, dtype))
    return _bisection_root(fn, lower, upper, args)


@functools.partial(jax.custom_jvp, nondiff_argnums=(0,))
def _bisection_root(fn, lower, upper, args):
    tol = _solver_tolerance(jnp.result_type(float))
    solution = optx.root_find(
        fn,
        optx.Bisection(rtol=tol, atol=tol, flip=False),
        0.5 * (lower + upper),
        args,
        options=dict(lower=lower, upper=upper),
        max_steps=256,
        throw=False,  # the bracket always holds the root; no host callback in the program
    )
    return solution.value


@_bisection_root.defjvp
def _bisection_root_jvp(fn, primals, tangents):
    """The implicit-function derivative, written out for the scalar case. (Not
    optimistix's `ImplicitAdjoint`: it solves the 1 x 1 system with lineax, whose
    failure check is a host callback, and JAX never writes a program holding one to
    the persistent compilation cache. The two agree to the last bits: 5e-13 relative
    at most in the derivatives checked, CHANGELOG.md.)"""
    lower, upper, args = primals
    root = _bisection_root(fn, lower, upper, args)
    slope = jax.jvp(lambda y: fn(y, args), (root,), (jnp.ones_like(root),))[1]
    _, residual_tangent = jax.jvp(lambda a: fn(root, a), (args,), (tangents[2],))
    return root, -(residual_tangent / slope)


def supersonic_mach(area_ratio: Scalar, gamma: Scalar) -> jax.Array:
    """Supersonic Mach number M > 1 with A/A*(M) = `area_ratio` (> 1)."""
    target = jnp.log(jnp.asarray(area_ratio, dtype=float))

    def residual(mach, args):
        log_target, gamma = args
        return log_area_ratio(mach, gamma) - log_target

    return increasing_root(residual, 1.0, MACH_UPPER, (target, jnp.asarray(gamma, float)))


def choked_mass_flow(
    pressure: Scalar, temperature: Scalar, gamma: Scalar, gas_constant: Scalar, throat_area: Scalar
) -> jax.Array:
    """Choked mass flow [kg/s] (Eq. 7 with a sonic throat):
    P_0 A* sqrt(gamma / (R T_0)) (2 / (gamma + 1))^((gamma + 1) / (2 (gamma - 1)))."""
    exponent = (gamma + 1.0) / (2.0 * (gamma - 1.0))
    return (
        pressure
        * throat_area
        * jnp.sqrt(gamma / (gas_constant * temperature))
        * (2.0 / (gamma + 1.0)) ** exponent
    )


def deflection_angle(mach: Scalar, shock_angle: Scalar, gamma: Scalar) -> jax.Array:
    """Flow deflection theta [rad] behind an oblique shock of angle beta [rad] (Eq. 50).

    tan(theta) = 2 cot(beta) (M^2 sin^2 beta - 1) / (M^2 (gamma + cos 2 beta) + 2).
    """
    numerator = 2.0 / jnp.tan(shock_angle) * (mach**2 * jnp.sin(shock_angle) ** 2 - 1.0)
    denominator = mach**2 * (gamma + jnp.cos(2.0 * shock_angle)) + 2.0
    return jnp.arctan(numerator / denominator)


def weak_shock_angle(mach: Scalar, deflection: Scalar, gamma: Scalar) -> jax.Array:
    """Weak-solution shock angle beta [rad] of Eq. 50 for upstream Mach `mach` and
    deflection `deflection` [rad].

    Closed form: Eq. 50 is a cubic in tan(beta); its weak root is
    tan(beta) = (M^2 - 1 + 2 lam cos((4 pi + acos chi)/3)) / (3 (1 + (gamma-1)/2 M^2) tan theta)
    with lam^2 = (M^2-1)^2 - 3 (1 + (gamma-1)/2 M^2)(1 + (gamma+1)/2 M^2) tan^2 theta and
    chi = ((M^2-1)^3 - 9 (1 + (gamma-1)/2 M^2)(1 + (gamma-1)/2 M^2 + (gamma+1)/4 M^4)
    tan^2 theta) / lam^3. Valid for `mach` above `detachment_mach`; below it the shock
    detaches and the result is meaningless (clipped, finite).
    """
    tan_theta = jnp.tan(deflection)
    m2 = mach**2
    a = 1.0 + 0.5 * (gamma - 1.0) * m2
    b = 1.0 + 0.5 * (gamma + 1.0) * m2
    lam2 = (m2 - 1.0) ** 2 - 3.0 * a * b * tan_theta**2
    lam = jnp.sqrt(jnp.maximum(lam2, jnp.finfo(jnp.result_type(lam2)).tiny))
    chi = ((m2 - 1.0) ** 3 - 9.0 * a * (a + 0.25 * (gamma + 1.0) * m2**2) * tan_theta**2) / lam**3
    chi = jnp.clip(chi, -1.0, 1.0)
    tan_beta = (m2 - 1.0 + 2.0 * lam * jnp.cos((4.0 * jnp.pi + jnp.arccos(chi)) / 3.0)) / (
        3.0 * a * tan_theta
    )
    return jnp.arctan(tan_beta)


def max_deflection_shock_angle(mach: Scalar, gamma: Scalar) -> jax.Array:
    """Shock angle beta [rad] of maximum deflection at Mach `mach` (closed form)."""
    m2 = mach**2
    root = jnp.sqrt((gamma + 1.0) * ((gamma + 1.0) * m2**2 + 8.0 * (gamma - 1.0) * m2 + 16.0))
    sin2 = ((gamma + 1.0) * m2 - 4.0 + root) / (4.0 * gamma * m2)
    return jnp.arcsin(jnp.sqrt(sin2))


def detachment_mach(deflection: Scalar, gamma: Scalar) -> jax.Array:
    """Smallest upstream Mach number at which a wedge of `deflection` [rad] holds an
    attached oblique shock (the maximum deflection equals `deflection`)."""

    def residual(mach, args):
        deflection, gamma = args
        beta = max_deflection_shock_angle(mach, gamma)
        return deflection_angle(mach, beta, gamma) - deflection

    args = (jnp.asarray(deflection, float), jnp.asarray(gamma, float))
    return increasing_root(residual, 1.0, MACH_UPPER, args)


def oblique_shock_pressure_ratio(mach: Scalar, shock_angle: Scalar, gamma: Scalar) -> jax.Array:
    """P_2 / P_1 = 1 + 2 gamma/(gamma+1) (M^2 sin^2 beta - 1) across an oblique shock
    (the inverse of f(M_i, beta) in Eq. 49)."""
    normal_mach2 = (mach * jnp.sin(shock_angle)) ** 2
    return 1.0 + 2.0 * gamma / (gamma + 1.0) * (normal_mach2 - 1.0)


class ExitState(eqx.Module):
    """Isentropic (attached, fully expanded-to-exit) nozzle flow of one configuration.

    **Fields:** `mach` M_e [-], `pressure` p_e [Pa], `temperature` T_e [K], `velocity`
    v_e [m/s], `mass_flow` |dM/dt| [kg/s] (choked, Eq. 7), `area` A_e [m^2], and
    `separated`: `None` (Eq. 8 throughout, the default) or a
    `separation.SeparatedThrust` (`separation.engine_state`).
    """

    mach: jax.Array
    pressure: jax.Array
    temperature: jax.Array
    velocity: jax.Array
    mass_flow: jax.Array
    area: jax.Array
    separated: eqx.Module | None = None


def nozzle_mass_flow(nozzle, chamber) -> jax.Array:
    """Choked mass flow |dM/dt| [kg/s] through the throat of `nozzle` (Eq. 7)."""
    return choked_mass_flow(
        chamber.pressure,
        chamber.temperature,
        chamber.gamma,
        chamber.gas_constant,
        nozzle.throat_area,
    )


def isentropic_velocity(mach: Scalar, chamber) -> jax.Array:
    """Flow speed [m/s] at Mach number `mach` in the isentropic expansion from `chamber`."""
    temperature = chamber.temperature / stagnation_temperature_ratio(mach, chamber.gamma)
    return mach * jnp.sqrt(chamber.gamma * chamber.gas_constant * temperature)


def exit_state(nozzle, chamber) -> ExitState:
    """Exit state of the isentropic nozzle flow for `Nozzle` and `Chamber` parameters.

    The paper's thrust (Eq. 8) uses this state throughout, also while the flow is separated
    inside the nozzle; so does this code (`docs/model.md#unstated-inputs`).
    """
    gamma = chamber.gamma
    mach = supersonic_mach(nozzle.area_ratio, gamma)
    temperature = chamber.temperature / stagnation_temperature_ratio(mach, gamma)
    pressure = chamber.pressure / stagnation_pressure_ratio(mach, gamma)
    velocity = isentropic_velocity(mach, chamber)
    mass_flow = nozzle_mass_flow(nozzle, chamber)
    return ExitState(mach, pressure, temperature, velocity, mass_flow, nozzle.exit_area)


def thrust(nozzle_exit: ExitState, ambient_pressure: Scalar) -> jax.Array:
    """Thrust [N] of Eq. 8: |dM/dt| v_e + (p_e - p_a) A_e; with `nozzle_exit.separated` set, the
    truncated-nozzle thrust while the flow separates (`separation` docstring)."""
    isentropic = (
        nozzle_exit.mass_flow * nozzle_exit.velocity
        + (nozzle_exit.pressure - ambient_pressure) * nozzle_exit.area
    )
    if nozzle_exit.separated is None:
        return isentropic
    return nozzle_exit.separated.thrust(ambient_pressure, isentropic)
