"""Fixed-step classic RK4 in `lax.scan`, the side force held constant over each step.

The paper integrates with "a fourth-order Runge Kutta algorithm" (Sec. IV) without a
step size; the default dt = 1 ms follows NOTES §7.

A side-force model is an `equinox.Module` (so that its arrays are traced, not baked in)
with `prepare(params, dt)`, which returns the per-flight model: its `init()` gives the
initial carry (e.g. the state of an OU process, or `None`) and
`model(step, t, state, carry) -> ((F_sy, F_sz), carry)` is evaluated once per step, from
the state at the start of step `step`, and held over the four RK stages, as a sampled
random load must be (`step_function` samples it at the end of the previous step and
carries it: the same numbers, measured twice as fast).
`ConstantSideForce` and `sideload.RandomSideLoad` implement it.
"""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import jax.tree_util as jtu
from jaxtyping import Array, ArrayLike, Float, Int

from ..model import _dynamics as dynamics
from ..model._dynamics import State
from ..model._gasdynamics import ExitState, nozzle_mass_flow
from ..model._params import ParameterError, RocketParams, check_propellant
from ..model._separation import engine_state


class ConstantSideForce(eqx.Module):
    """A fixed body-frame side load (F_sy, F_sz) [N]; `(0, 0)` is the no-side-load flight."""

    force: Float[Array, "2"] = eqx.field(
        default=(0.0, 0.0), converter=lambda v: jnp.asarray(v, dtype=float)
    )

    def prepare(self, params, dt) -> ConstantSideForce:
        del params, dt
        return self

    def init(self):
        return None

    def __call__(self, step: Int[ArrayLike, ""], t: Float[ArrayLike, ""], state: State, carry):
        del step, t, state
        return self.force, carry


class Trajectory(eqx.Module):
    """Saved states of one flight.

    **Fields:** `t` [s] (n_saved,), `state` (`State` with arrays (n_saved, 3)),
    `mass` [kg] (n_saved,), `side_force` [N] (n_saved, 2): the force held over the step
    that starts at each saved time (the last row repeats the previous step's force).
    """

    t: Float[Array, " n"]
    state: State
    mass: Float[Array, " n"]
    side_force: Float[Array, "n 2"]


def rk4_step(t, state: State, dt, side_force, params: RocketParams, exit: ExitState) -> State:
    """One classic RK4 step of size `dt`; `side_force` and whether the engine burns are
    sampled at the step start and held over the four stages."""
    burning = t < params.flight.burn_time

    def f(time, y):
        return dynamics.state_derivative(time, y, side_force, params, exit, burning)

    def axpy(a, x, y):
        return jtu.tree_map(lambda xi, yi: yi + a * xi, x, y)

    k1 = f(t, state)
    k2 = f(t + 0.5 * dt, axpy(0.5 * dt, k1, state))
    k3 = f(t + 0.5 * dt, axpy(0.5 * dt, k2, state))
    k4 = f(t + dt, axpy(dt, k3, state))
    increment = jtu.tree_map(lambda a, b, c, d: (a + 2.0 * b + 2.0 * c + d) / 6.0, k1, k2, k3, k4)
    return axpy(dt, increment, state)


def step_count(dt: float, t_final: float, save_every: int) -> int:
    """Number of RK4 steps; raises `ParameterError` for a bad grid."""
    if not (math.isfinite(dt) and dt > 0.0):
        raise ParameterError(f"dt = {dt} is not allowed: it must be finite and > 0")
    if not (math.isfinite(t_final) and t_final > 0.0):
        raise ParameterError(f"t_final = {t_final} is not allowed: it must be finite and > 0")
    if not (isinstance(save_every, int) and save_every >= 1):
        raise ParameterError(
            f"save_every = {save_every} is not allowed: it must be an integer >= 1"
        )
    n_steps = round(t_final / dt)
    if n_steps < 1 or abs(n_steps * dt - t_final) > 1e-9 * max(1.0, t_final):
        raise ParameterError(
            f"t_final = {t_final} is not a whole number of steps dt = {dt}: "
            f"choose dt so that t_final / dt is an integer"
        )
    if n_steps % save_every:
        raise ParameterError(
            f"save_every = {save_every} does not divide the {n_steps} steps of "
            f"t_final / dt: choose a divisor of {n_steps}"
        )
    return n_steps


def initial_carry(model, initial_state: State):
    """The scan carry `(state, noise, force)` at step 0 for a *prepared* side-force model:
    the force of step 0 is sampled from `initial_state`."""
    force, noise = model(0, jnp.zeros(()), initial_state, model.init())
    return initial_state, noise, force


def step_function(params: RocketParams, model, exit: ExitState, dt):
    """The `lax.scan` body of a flight, `(state, noise, force), step -> (carry, force)`,
    for a *prepared* side-force model (the result of `model.prepare(params, dt)`); start
    it from `initial_carry`.

    Step n flies RK4 with the force sampled at its start, then samples the force of step
    n + 1 from the state it ends in and carries it. Same numbers as sampling at the top of
    each step, but the force enters the RK stages as a loop-carried value: XLA would
    otherwise fuse (and so repeat) the random draw into each of the four stages, measured
    to double the cost of a step (`benchmarks/README.md`).
    """

    def one_step(carry, step):
        state, noise, force = carry
        state = rk4_step(step * dt, state, dt, force, params, exit)
        next_force, noise = model(step + 1, (step + 1) * dt, state, noise)
        return (state, noise, next_force), force

    return one_step


def _fly(params, side_force_model, initial_state, dt, n_steps: int, save_every: int):
    exit = engine_state(params)
    model = side_force_model.prepare(params, dt)
    one_step = step_function(params, model, exit, dt)

    def save_block(carry, block):
        steps = block * save_every + jnp.arange(save_every)
        carry, forces = jax.lax.scan(one_step, carry, steps)
        return carry, (carry[0], forces[0])

    n_blocks = n_steps // save_every
    _, (saved, forces) = jax.lax.scan(
        save_block, initial_carry(model, initial_state), jnp.arange(n_blocks)
    )
    states = jtu.tree_map(lambda a, b: jnp.concatenate([a[None], b]), initial_state, saved)
    t = jnp.arange(n_blocks + 1) * (save_every * dt)
    mass = dynamics.mass_properties(t, params, exit).mass
    forces = jnp.concatenate([forces, forces[-1:]])
    return Trajectory(t=t, state=states, mass=mass, side_force=forces)


fly = eqx.filter_jit(_fly)
"""Jitted `_fly(params, side_force_model, initial_state, dt, n_steps, save_every)`: compiled
once per (n_steps, save_every, PyTree structure); new parameter values do not retrace."""


def simulate(
    params: RocketParams,
    *,
    dt: float = 1.0e-3,
    t_final: float = 25.0,
    save_every: int = 10,
    side_force=None,
    initial_state: State | None = None,
) -> Trajectory:
    """Fly one configuration with fixed-step RK4.

    **Arguments:**

    - `params`: `RocketParams` (e.g. `presets.paper()`).
    - `dt`: step [s] (default 1 ms).
    - `t_final`: end time [s]; must be a whole number of steps.
    - `save_every`: save every k-th step (k must divide the step count); t = 0 is saved too.
    - `side_force`: a side-force model (see the module docstring), e.g.
      `sideload.RandomSideLoad`, or a pair of numbers for a constant force [N]; `None` is
      no side load.
    - `initial_state`: `State` at t = 0; default at rest, vertical.

    **Returns:** a `Trajectory`.
    """
    n_steps = step_count(float(dt), float(t_final), save_every)
    if side_force is None or not hasattr(side_force, "prepare"):
        side_force = ConstantSideForce(jnp.zeros(2) if side_force is None else side_force)
    if initial_state is None:
        initial_state = State.at_rest()
    check_propellant(params, mass_flow(params))
    return fly(params, side_force, initial_state, jnp.asarray(dt, dtype=float), n_steps, save_every)


def mass_flow(params: RocketParams) -> jax.Array:
    """Choked mass flow |dM/dt| [kg/s] of `params` (Eq. 7)."""
    return nozzle_mass_flow(params.nozzle, params.chamber)


def final_state(trajectory: Trajectory) -> State:
    """The last saved state."""
    return jtu.tree_map(lambda a: a[-1], trajectory.state)
