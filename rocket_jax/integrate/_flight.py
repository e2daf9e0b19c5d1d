"""Fixed-step classic RK4 in `lax.scan`, the side force held constant over each step.

The paper integrates with "a fourth-order Runge Kutta algorithm" (Sec. IV) without a
step size; the default dt = 1 ms is the project's choice (`docs/model.md#unstated-inputs`).
The side force comes from a side-force model (`model._side_force`), sampled once per step
from the state at the step's start and held over the four RK stages (`step_function`
samples it at the end of the previous step and carries it: the same numbers, measured
twice as fast). `ConstantSideForce` and `RandomSideLoad` implement the interface.
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import jax.tree_util as jtu
import numpy as np
from jaxtyping import Array, Bool, Float

from ..core._precision import cast_inputs, check_precision, traced_in
from ..model import _dynamics as dynamics
from ..model import _state as states
from ..model._control import sensor_key
from ..model._gasdynamics import ExitState, nozzle_mass_flow
from ..model._params import RocketParams, check_propellant
from ..model._separation import engine_state
from ..model._side_force import AbstractSideForce, ConstantSideForce
from ..model._state import State
from ..model._turbulence import gust_key
from ._grid import TimeGrid
from ._observers import initial_accumulators, observe, observed_step


class Trajectory(eqx.Module):
    """Saved states of one flight.

    **Fields:** `t` [s] (n_saved,), `state` (`State` with arrays (n_saved, 3)),
    `mass` [kg] (n_saved,), `side_force` [N] (n_saved, 2): the force held over the step
    that starts at each saved time (the last row repeats the previous step's force);
    `impact_time` [s] and `impact_position` [m] (3,): when and where the rocket came
    back to the ground (X = 0), `inf` and zeros if it did not (`Landing`).
    """

    t: Float[Array, " n"]
    state: State
    mass: Float[Array, " n"]
    side_force: Float[Array, "n 2"]
    impact_time: Float[Array, ""] = eqx.field(default_factory=lambda: jnp.asarray(jnp.inf))
    impact_position: Float[Array, "3"] = eqx.field(default_factory=lambda: jnp.zeros(3))


class Landing(eqx.Module):
    """Ground impact, carried through a flight: `landed`, and the `time` [s] and
    `position` [m] of the impact (`inf` and zeros before it).

    A step that ends below the pad (X < 0) is cut at the crossing: the state is
    interpolated linearly within the step to X = 0, and the flight stays there, every
    later state equal to the state at impact (the rocket has come down; it is kept in
    the statistics, not flagged: `docs/model.md#ground-impact`). A rocket whose thrust
    does not lift it lands at t = 0.
    """

    landed: Bool[Array, ""]
    time: Float[Array, ""]
    position: Float[Array, "3"]

    @classmethod
    def none(cls, state: State) -> Landing:
        return cls(
            jnp.asarray(False),
            jnp.asarray(jnp.inf, dtype=state.position.dtype),
            jnp.zeros_like(state.position),
        )


def ground(state: State, stepped: State, landing: Landing, t, dt) -> tuple[State, Landing]:
    """The state after a step from `state` to `stepped` over [t, t + dt], with the ground
    at X = 0 (`Landing`), and the updated landing record."""
    height, next_height = state.position[0], stepped.position[0]
    impact = (next_height < 0.0) & ~landing.landed
    drop = height - next_height
    fraction = jnp.clip(jnp.where(impact, height / jnp.where(impact, drop, 1.0), 0.0), 0.0, 1.0)
    at_impact = jtu.tree_map(lambda a, b: a + fraction * (b - a), state, stepped)
    at_impact = dataclasses.replace(at_impact, position=at_impact.position.at[0].set(0.0))
    at_impact = states.refresh_attitude(at_impact)  # a unit quaternion again
    new_state = jtu.tree_map(
        lambda old, new, cut: jnp.where(landing.landed, old, jnp.where(impact, cut, new)),
        state,
        stepped,
        at_impact,
    )
    new_landing = Landing(
        landed=landing.landed | impact,
        time=jnp.where(impact, t + fraction * dt, landing.time),
        position=jnp.where(impact, at_impact.position, landing.position),
    )
    return new_state, new_landing


_state_derivative = jax.jit(dynamics.state_derivative)
"""The right-hand side as a nested jitted call: traced once for the four RK stages."""


def rk4_step(
    t, state: State, dt, side_force, params: RocketParams, nozzle_exit: ExitState
) -> State:
    """One classic RK4 step of size `dt`; `side_force` and whether the engine burns are
    sampled at the step start and held over the four stages."""
    change = rk4_change(t, state, dt, side_force, params, nozzle_exit)
    return jtu.tree_map(jnp.add, state, change)


def rk4_change(
    t, state: State, dt, side_force, params: RocketParams, nozzle_exit: ExitState
) -> State:
    """The change dt (k1 + 2 k2 + 2 k3 + k4) / 6 of the state over one RK4 step
    (`rk4_step`)."""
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
    return jtu.tree_map(lambda x: dt * x, increment)


def compensated_add(state: State, change: State, rounding: State | None):
    """`state + change`, with Kahan's compensation `rounding` (the low-order part lost by
    the previous additions) when it is not `None`; returns (new state, new rounding).

    float32 programs carry it: a float32 altitude of 15 m is stored to 1e-6 m, and the
    rounding of 1000 such additions swamps the ensemble spread of the altitude at 1 s
    (measured: 1.4e-3 relative error in its standard deviation without, see
    `docs/benchmarks.md`). float64 programs carry `None`: plain additions.
    """
    if rounding is None:
        return jtu.tree_map(jnp.add, state, change), None
    corrected = jtu.tree_map(jnp.subtract, change, rounding)
    total = jtu.tree_map(jnp.add, state, corrected)
    lost = jtu.tree_map(lambda t, s, y: (t - s) - y, total, state, corrected)
    return total, lost


class FlightCarry(eqx.Module):
    """What one RK4 step hands the next (the `lax.scan` carry of a flight).

    **Fields:** `state` (`State`) at the step's start; `noise`, the side-force model's
    own state (e.g. an Ornstein-Uhlenbeck value; a PyTree, empty for most models);
    `force` [N] (2,), the body-frame side force sampled from `state` and held over the
    step (`step_function`); `rounding`, the Kahan compensation of `compensated_add`
    (zeros in float32 programs, `None` in float64); `landing` (`Landing`).
    """

    state: State
    noise: object
    force: Float[Array, "2"]
    rounding: State | None
    landing: Landing


class RealizationStreams(eqx.Module):
    """A realization's random streams beside its side loads, from the key of its
    prepared side-force model (`realization_key`): `sensor` (`model._control.sensor_key`)
    and `gust` (`model._turbulence.gust_key`), both `None` without a key."""

    sensor: jax.Array | None
    gust: jax.Array | None

    @classmethod
    def of(cls, model) -> RealizationStreams:
        key = model.realization_key()
        if key is None:
            return cls(None, None)
        return cls(sensor_key(key), gust_key(key))


def initial_carry(model, initial_state: State, params, dt) -> FlightCarry:
    """The `FlightCarry` at step 0 for a *prepared* side-force model: the force of step 0
    is sampled from `initial_state`, and so is a sampled controller's demand; with
    turbulence and a realization key, the gust field starts stationary."""
    keys = RealizationStreams.of(model)
    initial_state = states.with_controller_memory(initial_state, params)
    initial_state = states.sample_controller(initial_state, params, 0, dt, keys.sensor)
    initial_state = states.with_gust(initial_state, params, keys.gust)
    force, noise = model(0, jnp.zeros(()), initial_state, model.init())
    rounding = None if jax.config.jax_enable_x64 else jtu.tree_map(jnp.zeros_like, initial_state)
    return FlightCarry(initial_state, noise, force, rounding, Landing.none(initial_state))


def step_function(params: RocketParams, model, nozzle_exit: ExitState, dt):
    """The `lax.scan` body of a flight, `(FlightCarry, step) -> (FlightCarry, force)`,
    for a *prepared* side-force model (the result of `model.prepare(params, dt)`); start
    it from `initial_carry`. `force` is the side force the step flew.

    Step n flies RK4 with the force sampled at its start, then samples the force of step
    n + 1 from the state it ends in and carries it; a step that ends below the pad is cut
    at the ground (`ground`). Same numbers as sampling at the top of
    each step, but the force enters the RK stages as a loop-carried value: XLA would
    otherwise fuse (and so repeat) the random draw into each of the four stages, measured
    to double the cost of a step (`benchmarks/README.md`).
    """

    keys = RealizationStreams.of(model)

    def one_step(carry: FlightCarry, step):
        state, force = carry.state, carry.force
        change = rk4_change(step * dt, state, dt, force, params, nozzle_exit)
        stepped, rounding = compensated_add(state, change, carry.rounding)
        stepped = states.refresh_attitude(stepped)
        state, landing = ground(state, stepped, carry.landing, step * dt, dt)
        state = states.sample_controller(state, params, step + 1, dt, keys.sensor)
        state = states.sample_gust(state, params, step + 1, dt, keys.gust)
        next_force, noise = model(step + 1, (step + 1) * dt, state, carry.noise)
        return FlightCarry(state, noise, next_force, rounding, landing), force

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
    return observed_flight(
        params, side_force_model, initial_state, dt, n_intervals, save_every, nozzle_exit
    )[0]


def observed_flight(
    params,
    side_force_model,
    initial_state,
    dt,
    n_intervals: int,
    save_every,
    nozzle_exit=None,
    observers: tuple = (),
):
    """`flight`, with every step also seen by `observers` (a tuple of
    `integrate._observers.AbstractObserver`): returns `(Trajectory, accumulators)`."""
    static = isinstance(save_every, int | np.integer)
    nozzle_exit = engine_state(params) if nozzle_exit is None else nozzle_exit
    model = side_force_model.prepare(params, dt)
    step = observed_step(step_function(params, model, nozzle_exit, dt), observers)

    def steps_between_saves(carry, first):
        if static:
            body = lambda c, i: (step(c, i), None)  # noqa: E731
            return jax.lax.scan(body, carry, first + jnp.arange(save_every))[0]
        return jax.lax.fori_loop(0, save_every, lambda i, c: step(c, first + i), carry)

    def save_block(carry, block):
        held = carry[0].force  # the force held over the block's first step
        carry = steps_between_saves(carry, block * save_every)
        return carry, (carry[0].state, held)

    start = initial_carry(model, initial_state, params, dt)
    start = (start, initial_accumulators(observers, start))
    (final, accumulators), (saved, forces) = jax.lax.scan(
        save_block, start, jnp.arange(n_intervals)
    )
    landing = final.landing
    first = start[0].state  # with a sampled controller's memory of step 0
    states = jtu.tree_map(lambda a, b: jnp.concatenate([a[None], b]), first, saved)
    t = jnp.arange(n_intervals + 1) * (save_every * dt)
    mass = dynamics.mass_properties(t, params, nozzle_exit).mass
    forces = jnp.concatenate([forces, forces[-1:]])
    trajectory = Trajectory(
        t=t,
        state=states,
        mass=mass,
        side_force=forces,
        impact_time=landing.time,
        impact_position=landing.position,
    )
    return trajectory, accumulators


def fly_observed(params, side_force, dt, n_steps: int, observers: tuple, initial_state=None):
    """`observe` one flight of `params` from the launch state (or `initial_state`) with the
    unprepared side-force model `side_force` (e.g. one realization's `RandomSideLoad`),
    step `dt` [s], saving nothing: returns `(final FlightCarry, accumulators)`."""
    model = side_force.prepare(params, dt)
    one_step = step_function(params, model, engine_state(params), dt)
    initial_state = states.launch_state(params) if initial_state is None else initial_state
    return observe(one_step, initial_carry(model, initial_state, params, dt), observers, n_steps)


def _fly(params, side_force_model, initial_state, dt, n_steps: int, save_every: int):
    return flight(params, side_force_model, initial_state, dt, n_steps // save_every, save_every)


fly = eqx.filter_jit(_fly)
"""Jitted `_fly(params, side_force_model, initial_state, dt, n_steps, save_every)`: compiled
once per (n_steps, save_every, PyTree structure); new parameter values do not retrace."""


def _fly_with(params, side_force_model, initial_state, dt, n_steps: int, save_every, observers):
    intervals = n_steps // save_every
    return observed_flight(
        params, side_force_model, initial_state, dt, intervals, save_every, observers=observers
    )


fly_with = eqx.filter_jit(_fly_with)
"""Jitted `_fly_with(...)`: `fly` with `observers`, returning `(Trajectory, accumulators)`."""


def simulate(
    params: RocketParams,
    grid: TimeGrid | None = None,
    side_force: AbstractSideForce | tuple[float, float] | None = None,
    initial_state: State | None = None,
    precision: str = "float64",
) -> Trajectory:
    """Fly one configuration with fixed-step RK4.

    **Arguments:**

    - `params`: `RocketParams` (e.g. `presets.paper()`).
    - `grid`: the `TimeGrid` (default `TimeGrid()`: dt = 1 ms to 25 s, every 10th step
      saved).
    - `side_force`: an `AbstractSideForce` (e.g. a `RandomSideLoad`), or a pair of numbers
      for a constant body-frame force (F_sy, F_sz) [N]; `None` is no side load.
    - `initial_state`: `State` at t = 0; default at rest with the attitude of
      `params.launch` (vertical unless set).
    - `precision`: `"float64"` (default, the reference) or `"float32"` (the whole flight
      in float32, with compensated state updates; its arrays come back in float32).

    **Returns:** a `Trajectory`.
    """
    return simulate_observed(params, grid, side_force, (), initial_state, precision)[0]


def simulate_observed(
    params: RocketParams,
    grid: TimeGrid | None = None,
    side_force: AbstractSideForce | tuple[float, float] | None = None,
    observers: tuple = (),
    initial_state: State | None = None,
    precision: str = "float64",
) -> tuple[Trajectory, tuple]:
    """`simulate`, with every RK4 step also seen by `observers` (a tuple of
    `AbstractObserver`s, e.g. `ensemble._peaks.GimbalPeaks`).

    **Returns:** `(Trajectory, accumulators)`, one accumulator per observer; without
    observers the trajectory is `simulate`'s, bit for bit.
    """
    grid = TimeGrid() if grid is None else grid
    if side_force is None:
        side_force = ConstantSideForce(jnp.zeros(2))
    elif not isinstance(side_force, AbstractSideForce):
        side_force = ConstantSideForce(side_force)
    if initial_state is None:
        initial_state = states.launch_state(params)
    check_propellant(params, mass_flow(params))
    check_precision(precision)
    inputs = cast_inputs((params, side_force, initial_state, np.float64(grid.dt)), precision)
    with traced_in(precision):
        if not observers:
            return fly(*inputs, grid.n_steps, grid.save_every), ()
        return fly_with(*inputs, grid.n_steps, grid.save_every, tuple(observers))


def mass_flow(params: RocketParams) -> jax.Array:
    """Choked mass flow |dM/dt| [kg/s] of `params` (Eq. 7)."""
    return nozzle_mass_flow(params.nozzle, params.chamber)


def final_state(trajectory: Trajectory) -> State:
    """The last saved state."""
    return jtu.tree_map(lambda a: a[-1], trajectory.state)
