"""Fixed-step classic RK4 in `lax.scan`, the side force held constant over each step.

The paper integrates with "a fourth-order Runge Kutta algorithm" (Sec. IV) without a
step size; the default dt = 1 ms is the project's choice (`docs/model.md#unstated-inputs`).
The side force comes from a side-force model (`model._side_force`), sampled once per step
from the state at the step's start and held over the four RK stages (`step_function`
samples it at the end of the previous step and carries it: the same numbers, measured
twice as fast). `ConstantSideForce` and `RandomSideLoad` implement the interface.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import jax.tree_util as jtu
from jaxtyping import Array, Float

from ..model import _dynamics as dynamics
from ..model._dynamics import State
from ..model._gasdynamics import ExitState, nozzle_mass_flow
from ..model._params import RocketParams, check_propellant
from ..model._separation import engine_state
from ..model._side_force import AbstractSideForce, ConstantSideForce
from ._grid import TimeGrid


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


_state_derivative = jax.jit(dynamics.state_derivative)
"""The right-hand side as a nested jitted call: traced once for the four RK stages."""


def rk4_step(
    t, state: State, dt, side_force, params: RocketParams, nozzle_exit: ExitState
) -> State:
    """One classic RK4 step of size `dt`; `side_force` and whether the engine burns are
    sampled at the step start and held over the four stages."""
    burning = t < params.flight.burn_time

    def f(time, y):
        return _state_derivative(time, y, side_force, params, nozzle_exit, burning)

    def axpy(a, x, y):
        return jtu.tree_map(lambda xi, yi: yi + a * xi, x, y)

    k1 = f(t, state)
    k2 = f(t + 0.5 * dt, axpy(0.5 * dt, k1, state))
    k3 = f(t + 0.5 * dt, axpy(0.5 * dt, k2, state))
    k4 = f(t + dt, axpy(dt, k3, state))
    increment = jtu.tree_map(lambda a, b, c, d: (a + 2.0 * b + 2.0 * c + d) / 6.0, k1, k2, k3, k4)
    return axpy(dt, increment, state)


def initial_carry(model, initial_state: State):
    """The scan carry `(state, noise, force)` at step 0 for a *prepared* side-force model:
    the force of step 0 is sampled from `initial_state`."""
    force, noise = model(0, jnp.zeros(()), initial_state, model.init())
    return initial_state, noise, force


def step_function(params: RocketParams, model, nozzle_exit: ExitState, dt):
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
        state = rk4_step(step * dt, state, dt, force, params, nozzle_exit)
        next_force, noise = model(step + 1, (step + 1) * dt, state, noise)
        return (state, noise, next_force), force

    return one_step


def flight(
    params, side_force_model, initial_state, dt, n_intervals: int, save_every, nozzle_exit=None
):
    """Fly `n_intervals` x `save_every` steps; save t = 0 and every `save_every`-th state.

    `n_intervals` is static (it sets the saved shape). `save_every` is a Python int (the
    inner loop is a `lax.scan`, differentiable in reverse mode) or a traced integer (a
    `fori_loop` with a traced trip count, forward only): then one compiled program serves
    every step size with the same saved times, as in the dt study. Both give the same
    numbers. `nozzle_exit` is `engine_state(params)`, computed here unless given (the
    ensemble engine computes it once per run, outside its compiled block).
    """
    nozzle_exit = engine_state(params) if nozzle_exit is None else nozzle_exit
    model = side_force_model.prepare(params, dt)
    one_step = step_function(params, model, nozzle_exit, dt)

    def steps_between_saves(carry, first):
        if isinstance(save_every, int):
            return jax.lax.scan(one_step, carry, first + jnp.arange(save_every))[0]
        return jax.lax.fori_loop(0, save_every, lambda i, c: one_step(c, first + i)[0], carry)

    def save_block(carry, block):
        force = carry[2]  # the force held over the block's first step
        carry = steps_between_saves(carry, block * save_every)
        return carry, (carry[0], force)

    _, (saved, forces) = jax.lax.scan(
        save_block, initial_carry(model, initial_state), jnp.arange(n_intervals)
    )
    states = jtu.tree_map(lambda a, b: jnp.concatenate([a[None], b]), initial_state, saved)
    t = jnp.arange(n_intervals + 1) * (save_every * dt)
    mass = dynamics.mass_properties(t, params, nozzle_exit).mass
    forces = jnp.concatenate([forces, forces[-1:]])
    return Trajectory(t=t, state=states, mass=mass, side_force=forces)


def _fly(params, side_force_model, initial_state, dt, n_steps: int, save_every: int):
    return flight(params, side_force_model, initial_state, dt, n_steps // save_every, save_every)


fly = eqx.filter_jit(_fly)
"""Jitted `_fly(params, side_force_model, initial_state, dt, n_steps, save_every)`: compiled
once per (n_steps, save_every, PyTree structure); new parameter values do not retrace."""


def simulate(
    params: RocketParams,
    grid: TimeGrid | None = None,
    side_force: AbstractSideForce | tuple[float, float] | None = None,
    initial_state: State | None = None,
) -> Trajectory:
    """Fly one configuration with fixed-step RK4.

    **Arguments:**

    - `params`: `RocketParams` (e.g. `presets.paper()`).
    - `grid`: the `TimeGrid` (default `TimeGrid()`: dt = 1 ms to 25 s, every 10th step
      saved).
    - `side_force`: an `AbstractSideForce` (e.g. a `RandomSideLoad`), or a pair of numbers
      for a constant body-frame force (F_sy, F_sz) [N]; `None` is no side load.
    - `initial_state`: `State` at t = 0; default at rest, vertical.

    **Returns:** a `Trajectory`.
    """
    grid = TimeGrid() if grid is None else grid
    if side_force is None:
        side_force = ConstantSideForce(jnp.zeros(2))
    elif not isinstance(side_force, AbstractSideForce):
        side_force = ConstantSideForce(side_force)
    if initial_state is None:
        initial_state = State.at_rest()
    check_propellant(params, mass_flow(params))
    dt = jnp.asarray(grid.dt, dtype=float)
    return fly(params, side_force, initial_state, dt, grid.n_steps, grid.save_every)


def mass_flow(params: RocketParams) -> jax.Array:
    """Choked mass flow |dM/dt| [kg/s] of `params` (Eq. 7)."""
    return nozzle_mass_flow(params.nozzle, params.chamber)


def final_state(trajectory: Trajectory) -> State:
    """The last saved state."""
    return jtu.tree_map(lambda a: a[-1], trajectory.state)
