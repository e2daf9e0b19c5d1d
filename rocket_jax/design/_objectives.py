"""Design sensitivities: differentiable ensemble objectives with common random numbers.

An objective is a statistic of an ensemble of N realizations at time T (= `time`):

| name | definition | unit |
| --- | --- | --- |
| `mean_altitude` | mean of X(T) | m |
| `mean_speed` | mean of abs(v(T)) | m/s |
| `rms_lateral` | sqrt(mean(Y(T)^2 + Z(T)^2)) | m |
| `rms_rate` | sqrt(mean(w_y(T)^2 + w_z(T)^2)), pitch and yaw rate | rad/s |
| `side_load_impulse` | mean of the integral over [0, T] of abs(F_s) dt | N s |

**Common random numbers.** Realization i always draws its side loads from
`fold_in(PRNGKey(seed), i)` (`sideload`), whatever the parameter values: the objective is
then a smooth function of the parameters for fixed keys (once the side-load end is
smoothed, below), its AD gradient is the pathwise derivative, and finite differences of
`value` with the same seed check it.

**Side-load end.** The paper's hard switch when the shock leaves the nozzle loses the
derivative of the end time (see `sideload`). Studies here use the smooth gate by
default, `gate_width` = `DEFAULT_GATE_WIDTH` = 0.02; `gate_width=0` restores the
paper's switch, whose AD gradient then misses the end-time term.

**Evaluation.** Every objective is g(mean over realizations of a per-realization
quantity q_i), with g the identity or the square root. The means are sums over fixed
blocks of realizations, merged in block order on the host, so memory does not grow with
N. Reverse mode (`value_and_grad`, all parameters at once) keeps one RK4-step carry per
step on its tape (`jax.checkpoint` on each step); forward mode (`value_and_derivative`,
one direction, all five objectives at once) keeps no tape and serves scalar studies such
as the area ratio (`area_ratio`). Each block program is compiled once per study
configuration (`eqx.debug.get_num_traces` counts it) and reused for every parameter
value, objective and block.
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import jax.tree_util as jtu
import numpy as np
from jaxtyping import Array, Float

from ..core._progress import AbstractProgressMeter, NoProgressMeter
from ..ensemble._executor import AbstractBlockJob, AbstractExecutor
from ..ensemble._realizations import Realizations
from ..integrate._flight import initial_carry, step_function
from ..integrate._grid import TimeGrid, step_count
from ..model._dynamics import launch_state
from ..model._params import ParameterError, RocketParams, field_names, get_value
from ..model._separation import engine_state
from ..model._sideload import SideLoadSpec

OBJECTIVES = {
    "mean_altitude": "mean altitude X(T) [m]",
    "mean_speed": "mean speed |v(T)| [m/s]",
    "rms_lateral": "RMS lateral displacement sqrt(<Y^2 + Z^2>) at T [m]",
    "rms_rate": "RMS pitch/yaw rate sqrt(<w_y^2 + w_z^2>) at T [rad/s]",
    "side_load_impulse": "mean side-load impulse <integral |F_s| dt> over [0, T] [N s]",
}
"""Objective names and what they measure."""

_ROOT_OF_MEAN = {"rms_lateral", "rms_rate"}
DEFAULT_GATE_WIDTH = 0.02
"""Default relative width of the smooth side-load end in design studies (`sideload`)."""
DEFAULT_BLOCK = 50


def _safe_norm(vector: Float[Array, " k"]) -> Float[Array, ""]:
    """Euclidean norm with a zero (not NaN) gradient at the zero vector (double where)."""
    square = jnp.sum(vector**2)
    positive = square > 0.0
    return jnp.where(positive, jnp.sqrt(jnp.where(positive, square, 1.0)), 0.0)


class Study(eqx.Module):
    """One ensemble-objective configuration: which realizations and time grid.

    **Fields:** `realizations` (`Realizations`: side load, seed, n, block), `dt` [s], and,
    static, `n_steps` (RK4 steps to T). Build it with `make_study`.
    """

    realizations: Realizations
    dt: Array
    n_steps: int = eqx.field(static=True)

    @property
    def n(self) -> int:
        """Number of realizations."""
        return self.realizations.n

    @property
    def block(self) -> int:
        """Realizations per compiled block."""
        return self.realizations.block

    def outcome(self, params: RocketParams, index) -> Float[Array, "5"]:
        """Per-realization quantities q_i = (X, |v|, Y^2 + Z^2, w_y^2 + w_z^2, impulse) at T."""
        prepared = self.realizations.side_force(index).prepare(params, self.dt)
        one_step = step_function(params, prepared, engine_state(params), self.dt)

        @jax.checkpoint
        def body(carry, step):
            flight, impulse = carry
            flight, force = one_step(flight, step)
            return (flight, impulse + self.dt * _safe_norm(force)), None

        start = (initial_carry(prepared, launch_state(params)), jnp.zeros(()))
        ((state, *_), impulse), _ = jax.lax.scan(body, start, jnp.arange(self.n_steps))
        return jnp.stack(
            [
                state.position[0],
                _safe_norm(state.velocity),
                state.position[1] ** 2 + state.position[2] ** 2,
                state.omega[1] ** 2 + state.omega[2] ** 2,
                impulse,
            ]
        )

    def block_sum(self, params: RocketParams, first) -> Float[Array, "5"]:
        """Sum of q_i over realizations first, ..., first + block - 1 (those < n)."""
        indices, valid = self.realizations.block_indices(first)
        q = jax.vmap(lambda i: self.outcome(params, i))(indices)
        return jnp.sum(jnp.where(valid[:, None], q, 0.0), axis=0)


def make_study(
    n: int = 100,
    seed: int = 0,
    *,
    grid: TimeGrid | None = None,
    side_load: SideLoadSpec | None = None,
    block: int | None = None,
) -> Study:
    """A `Study` of `n` realizations (seed `seed`) evaluated at T = `grid.t_final`.

    **Arguments:**

    - `grid`: the `TimeGrid` (default `TimeGrid()`, T = 25 s); its `save_every` is not
      used (objectives are read at T).
    - `side_load`: the `SideLoadSpec` (default `Direct()` x `PerStep()` with the smooth
      end `gate_width = DEFAULT_GATE_WIDTH` = 0.02; `gate_width = 0` is the paper's hard
      switch, whose AD gradient misses the end-time term).
    - `block`: realizations per compiled block (default min(n, 50)).
    """
    grid = TimeGrid() if grid is None else grid
    if side_load is None:
        side_load = SideLoadSpec(gate_width=DEFAULT_GATE_WIDTH)
    if isinstance(n, int) and not isinstance(n, bool) and block is None:
        block = min(n, DEFAULT_BLOCK)
    return Study(
        realizations=Realizations.of_seed(side_load, n, seed, block),
        dt=jnp.asarray(grid.dt, float),
        n_steps=step_count(grid.dt, grid.t_final, 1),
    )


# ------------------------------------------------------------- compiled block programs


@eqx.filter_jit
@eqx.debug.assert_max_traces(max_traces=None)
def _block_values(params, study: Study, first):
    return study.block_sum(params, first)


@eqx.filter_jit
@eqx.debug.assert_max_traces(max_traces=None)
def _block_value_and_grad(params, study: Study, first, column):
    def loss(p):
        sums = study.block_sum(p, first)
        return sums[column], sums

    return eqx.filter_value_and_grad(loss, has_aux=True)(params)


@eqx.filter_jit
@eqx.debug.assert_max_traces(max_traces=None)
def _block_jvp(params, tangent, study: Study, first):
    return eqx.filter_jvp(lambda p: study.block_sum(p, first), (params,), (tangent,))


def trace_counts() -> dict[str, int]:
    """How often each block program has been traced (compiled) in this process."""
    return {
        name: eqx.debug.get_num_traces(fn)
        for name, fn in (
            ("values", _block_values),
            ("value_and_grad", _block_value_and_grad),
            ("jvp", _block_jvp),
        )
    }


class _DesignJob(AbstractBlockJob):
    """A study's block sums for an executor: `program` is `"values"` (the sums of q),
    `"value_and_grad"` (sums and the gradient of column `column`) or `"jvp"` (sums and
    their derivative along `tangent`)."""

    params: RocketParams
    study: Study
    program: str = eqx.field(static=True)
    column: Array | None = None
    tangent: RocketParams | None = None

    def realization_steps_per_block(self) -> int:
        return self.study.block * self.study.n_steps

    def prepare(self, devices: list):
        inputs = (self.params, self.study, self.column, self.tangent)
        return [jax.device_put(inputs, device) for device in devices]

    def run_block(self, prepared, block_id: int):
        """The block's results as NumPy: sums, or (sums, gradient), or (sums, tangent)."""
        params, study, column, tangent = prepared[block_id % len(prepared)]
        first = jnp.asarray(block_id * study.block)
        if self.program == "values":
            out = _block_values(params, study, first)
        elif self.program == "value_and_grad":
            (_, sums), grads = _block_value_and_grad(params, study, first, column)
            out = (sums, grads)
        else:
            out = _block_jvp(params, tangent, study, first)
        return jax.device_get(out)


def _block_results(job: _DesignJob, executor: AbstractExecutor | None):
    """The job's block results in block order: on `executor`, or (None) one block after
    the other on the default device."""
    blocks = range(-(-job.study.n // job.study.block))
    if executor is not None:
        return executor.results(job, blocks)
    prepared = [(job.params, job.study, job.column, job.tangent)]
    return (job.run_block(prepared, block_id) for block_id in blocks)


def _finish(name: str, moment: float, tangent):
    """Objective value and its derivative (a number or a PyTree) from the mean of q."""
    if name not in _ROOT_OF_MEAN:
        return moment, tangent
    value = float(np.sqrt(max(moment, 0.0)))
    factor = 0.5 / value if value > 0.0 else 0.0
    return value, jtu.tree_map(lambda g: g * factor, tangent)


def _check_objective(name: str) -> int:
    if name not in OBJECTIVES:
        raise ParameterError(f"unknown objective {name!r}; choose from {', '.join(OBJECTIVES)}")
    return list(OBJECTIVES).index(name)


# ------------------------------------------------------------------------ public API


def evaluate(
    params: RocketParams, study: Study, executor: AbstractExecutor | None = None
) -> dict[str, float]:
    """Every objective's value, keyed by name (`executor`: where the blocks run, default
    one after the other on the default device; the sums are added in block order, so
    the values do not depend on it)."""
    job = _DesignJob(params, study, "values")
    total = sum(np.asarray(sums) for sums in _block_results(job, executor))
    means = np.asarray(total) / study.n
    return {
        name: _finish(name, float(mean), 0.0)[0]
        for name, mean in zip(OBJECTIVES, means, strict=True)
    }


def value_and_grad(
    params: RocketParams, objective: str, study: Study, executor: AbstractExecutor | None = None
):
    """Value of `objective` and its gradient with respect to every float field
    (`executor`: as for `evaluate`).

    **Returns:** `(value, gradient)`, the gradient a `RocketParams` whose fields hold
    d objective / d field (reverse mode, `eqx.filter_value_and_grad`); read one with
    `params.get_value(gradient, "nozzle.exit_radius")`.
    """
    column = jnp.asarray(_check_objective(objective))
    total, grads = None, None
    job = _DesignJob(params, study, "value_and_grad", column=column)
    for sums, block_grads in _block_results(job, executor):
        total = sums if total is None else total + sums
        grads = block_grads if grads is None else jtu.tree_map(np.add, grads, block_grads)
    mean = float(total[column]) / study.n
    mean_grads = jtu.tree_map(lambda g: g / study.n, grads)
    return _finish(objective, mean, mean_grads)


def value_and_derivative(
    params: RocketParams,
    direction: RocketParams,
    study: Study,
    executor: AbstractExecutor | None = None,
):
    """Every objective and its derivative along `direction` (forward mode; `executor`:
    as for `evaluate`).

    **Arguments:** `direction`: a tangent with the structure of `params`, e.g.
    `parameter_direction(params, "nozzle.exit_radius")`.

    **Returns:** `(values, derivatives)`, two dicts keyed by objective name.
    """
    total, total_tangent = 0.0, 0.0
    job = _DesignJob(params, study, "jvp", tangent=direction)
    for sums, tangent in _block_results(job, executor):
        total, total_tangent = total + sums, total_tangent + tangent
    values, derivatives = {}, {}
    for k, name in enumerate(OBJECTIVES):
        values[name], derivatives[name] = _finish(
            name, float(total[k]) / study.n, float(total_tangent[k]) / study.n
        )
    return values, derivatives


def parameter_direction(params: RocketParams, name: str, scale: float = 1.0) -> RocketParams:
    """The tangent that moves field `name` (`section.field`) at rate `scale`, nothing else."""
    get_value(params, name)  # raises ParameterError for an unknown name
    zeros = jtu.tree_map(jnp.zeros_like, params)
    section, field = name.split(".")
    return eqx.tree_at(
        lambda p: getattr(getattr(p, section), field), zeros, jnp.asarray(scale, float)
    )


def physical_parameters(params: RocketParams) -> list[str]:
    """The float fields a sensitivity table covers (every `section.field` that is set)."""
    return [name for name in field_names(params) if get_value(params, name) is not None]


@dataclasses.dataclass(frozen=True)
class Sensitivity:
    """Elasticities e = (dJ/dp) p / J of each objective J to each parameter p.

    **Fields:** `parameters` (names), `values` (parameter values), `objectives` (names),
    `objective_values` (J), `gradients` and `elasticities`, arrays (objectives,
    parameters); an elasticity is NaN where J = 0.
    """

    parameters: tuple[str, ...]
    values: np.ndarray
    objectives: tuple[str, ...]
    objective_values: np.ndarray
    gradients: np.ndarray
    elasticities: np.ndarray

    def table(self) -> str:
        """A markdown table: one row per parameter, one column per objective."""
        head = "| parameter | value | " + " | ".join(self.objectives) + " |"
        rule = "| --- | --- | " + " | ".join("---" for _ in self.objectives) + " |"
        rows = [head, rule]
        for j, name in enumerate(self.parameters):
            cells = " | ".join(f"{e:.4g}" for e in self.elasticities[:, j])
            rows.append(f"| {name} | {self.values[j]:.6g} | {cells} |")
        return "\n".join(rows)

    def as_dict(self) -> dict:
        return {
            "parameters": list(self.parameters),
            "parameter_values": self.values.tolist(),
            "objectives": {
                name: {
                    "value": float(self.objective_values[i]),
                    "gradient": dict(zip(self.parameters, self.gradients[i].tolist(), strict=True)),
                    "elasticity": dict(
                        zip(self.parameters, _json_floats(self.elasticities[i]), strict=True)
                    ),
                }
                for i, name in enumerate(self.objectives)
            },
        }


def _json_floats(values) -> list:
    return [float(v) if np.isfinite(v) else None for v in values]


def sensitivity(
    params: RocketParams,
    study: Study,
    objectives=tuple(OBJECTIVES),
    progress: AbstractProgressMeter | None = None,
    executor: AbstractExecutor | None = None,
) -> Sensitivity:
    """Elasticities of `objectives` to every physical parameter (one reverse pass each;
    `executor`: as for `evaluate`)."""
    names = physical_parameters(params)
    values = np.array([float(get_value(params, name)) for name in names])
    objective_values, gradients = [], []
    progress = NoProgressMeter() if progress is None else progress
    for objective in progress.open(objectives, label="sensitivity"):
        value, grads = value_and_grad(params, objective, study, executor)
        objective_values.append(value)
        gradients.append([float(np.asarray(get_value(grads, name))) for name in names])
    objective_values = np.asarray(objective_values)
    gradients = np.asarray(gradients)
    with np.errstate(divide="ignore", invalid="ignore"):
        elasticities = np.where(
            objective_values[:, None] != 0.0,
            gradients * values[None, :] / objective_values[:, None],
            np.nan,
        )
    return Sensitivity(
        parameters=tuple(names),
        values=values,
        objectives=tuple(objectives),
        objective_values=objective_values,
        gradients=gradients,
        elasticities=elasticities,
    )
