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
derivative of the end time (see `closure`). Studies here use the smooth gate by
default, `gate_width` = `DEFAULT_GATE_WIDTH` = 0.02; `gate_width=0` restores the
paper's switch, whose AD gradient then misses the end-time term.

**Evaluation.** Every objective is g(mean over realizations of a per-realization
quantity q_i), with g the identity or the square root. The means are sums over fixed
blocks of realizations, merged in block order on the host, so memory does not grow with
N. Reverse mode (`estimate_with_grad`, all parameters at once) keeps one RK4-step carry
per step on its tape (`jax.checkpoint` on each step); forward mode (`estimates_along`,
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

from ..core._moments import CoMoments, Moments
from ..core._progress import AbstractProgressMeter, NoProgressMeter
from ..core._summation import pairwise_sum
from ..ensemble._executor import AbstractExecutor
from ..ensemble._realizations import Realizations
from ..integrate._flight import fly_observed
from ..integrate._grid import TimeGrid
from ..integrate._observers import AbstractObserver
from ..model._fields import field_names, get_value
from ..model._params import ParameterError, RocketParams
from ..model._sideload import SideLoadSpec
from ._estimators import from_moments, root_value
from ._study import (
    AbstractStudy,
    AbstractStudyJob,
    block_results,
    merged,
    study_fields,
)

OBJECTIVES = {
    "mean_altitude": "mean altitude X(T) [m]",
    "mean_speed": "mean speed |v(T)| [m/s]",
    "rms_lateral": "RMS lateral displacement sqrt(<Y^2 + Z^2>) at T [m]",
    "rms_rate": "RMS pitch/yaw rate sqrt(<w_y^2 + w_z^2>) at T [rad/s]",
    "side_load_impulse": "mean side-load impulse <integral |F_s| dt> over [0, T] [N s]",
}
"""Objective names and what they measure."""

_ROOT_OF_MEAN = {"rms_lateral", "rms_rate"}


def _safe_norm(vector: Float[Array, " k"]) -> Float[Array, ""]:
    """Euclidean norm with a zero (not NaN) gradient at the zero vector (double where)."""
    square = jnp.sum(vector**2)
    positive = square > 0.0
    return jnp.where(positive, jnp.sqrt(jnp.where(positive, square, 1.0)), 0.0)


class SideLoadImpulse(AbstractObserver):
    """The integral of |F_s| dt over the steps flown [N s] (right Riemann sum, the force
    held over each step). **Fields:** `dt` [s]."""

    dt: Array

    def init(self, start):
        return jnp.zeros(())

    def update(self, impulse, step, carry, force):
        return impulse + self.dt * _safe_norm(force)


class Study(AbstractStudy):
    """One ensemble-objective configuration: which realizations and time grid.

    **Fields:** `realizations` (`Realizations`: side load, seed, n, block), `dt` [s], and,
    static, `n_steps` (RK4 steps to T). Build it with `make_study`.
    """

    realizations: Realizations
    dt: Array
    n_steps: int = eqx.field(static=True)

    def outcome(self, params: RocketParams, index) -> Float[Array, "5"]:
        """Per-realization quantities q_i = (X, |v|, Y^2 + Z^2, w_y^2 + w_z^2, impulse) at T."""
        side_force = self.realizations.side_force(index)
        final, (impulse,) = fly_observed(
            params, side_force, self.dt, self.n_steps, (SideLoadImpulse(self.dt),)
        )
        state = final.state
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
        return pairwise_sum(jnp.where(valid[:, None], q, 0.0))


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
    return Study(**study_fields(n, seed, grid, side_load, block))


# ------------------------------------------------------------- compiled block programs


@eqx.filter_jit
@eqx.debug.assert_max_traces(max_traces=None)
def _block_values(params, study: Study, first):
    return study.block_sum(params, first)


@eqx.filter_jit
@eqx.debug.assert_max_traces(max_traces=None)
def _block_value_and_grad(params, study: Study, first, column):
    """The block's `ObjectiveMoments` of q and of the gradient of q[column], from each
    realization's own reverse-mode gradient (the same tape as the gradient of the sum)."""
    indices, valid = study.realizations.block_indices(first)

    def one(index):
        def loss(p):
            q = study.outcome(p, index)
            return q[column], q

        (_, q), grads = eqx.filter_value_and_grad(loss, has_aux=True)(params)
        return q, grads

    q, grads = jax.vmap(one)(indices)
    return ObjectiveMoments.of_block(q, q[:, column], grads, valid)


@eqx.filter_jit
@eqx.debug.assert_max_traces(max_traces=None)
def _block_jvp(params, tangent, study: Study, first):
    """The block's `ObjectiveMoments` of q and of its derivative along `tangent` (5,)."""
    indices, valid = study.realizations.block_indices(first)

    def one(index):
        return eqx.filter_jvp(lambda p: study.outcome(p, index), (params,), (tangent,))

    q, dq = jax.vmap(one)(indices)
    return ObjectiveMoments.of_block(q, q, dq, valid)


class ObjectiveMoments(eqx.Module):
    """The moments of a set of realizations for objectives and their derivatives.

    **Fields:** `q`: the `Moments` of q (5,); `pair`: the `CoMoments` of the q that pairs
    with the derivative d (one objective's, or all five) and d itself (the gradient of
    that objective's q, a PyTree like the parameters, or the five derivatives along a
    direction).
    """

    q: Moments
    pair: CoMoments

    @classmethod
    def of_block(cls, q, c, d, valid) -> ObjectiveMoments:
        """The moments of the block's valid realizations, in JAX."""
        return cls(Moments.of_block(q, valid), CoMoments.of_block(c, d, valid))

    def merge(self, other: ObjectiveMoments) -> ObjectiveMoments:
        """The moments of both sets (NumPy, on the host)."""
        return ObjectiveMoments(self.q.merge(other.q), self.pair.merge(other.pair))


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


class _AbstractDesignJob(AbstractStudyJob):
    """A study's blocks for an executor: each job type runs one block program."""

    params: eqx.AbstractVar[RocketParams]
    study: eqx.AbstractVar[Study]


class _ValuesJob(_AbstractDesignJob):
    """The sums of q over each block."""

    params: RocketParams
    study: Study

    def block(self, first):
        return _block_values(self.params, self.study, first)


class _GradientJob(_AbstractDesignJob):
    """The `ObjectiveMoments` of q and of the gradient of q[`column`] (reverse mode)."""

    params: RocketParams
    study: Study
    column: Array

    def block(self, first):
        return _block_value_and_grad(self.params, self.study, first, self.column)


class _DirectionJob(_AbstractDesignJob):
    """The `ObjectiveMoments` of q and of its derivative along `tangent` (forward mode)."""

    params: RocketParams
    study: Study
    tangent: RocketParams

    def block(self, first):
        return _block_jvp(self.params, self.tangent, self.study, first)


def _check_objective(name: str) -> int:
    if name not in OBJECTIVES:
        raise ParameterError(f"unknown objective {name!r}; choose from {', '.join(OBJECTIVES)}")
    return list(OBJECTIVES).index(name)


# ------------------------------------------------------------------------ public API


def evaluate_objectives(
    params: RocketParams, study: Study, executor: AbstractExecutor | None = None
) -> dict[str, float]:
    """Every objective's value, keyed by name (`executor`: where the blocks run, default
    one after the other on the default device; the sums are added in block order, so
    the values do not depend on it)."""
    job = _ValuesJob(params=params, study=study)
    total = sum(np.asarray(sums) for sums in block_results(job, executor))
    means = np.asarray(total) / study.n
    return {
        name: float(root_value(float(mean), name in _ROOT_OF_MEAN))
        for name, mean in zip(OBJECTIVES, means, strict=True)
    }


@dataclasses.dataclass(frozen=True)
class Estimate:
    """A Monte Carlo estimate of an objective and its derivative, with standard errors.

    **Fields:** `value` and `value_stderr`; `derivative` and `derivative_stderr` (numbers
    for a forward-mode direction, `RocketParams` PyTrees of the gradient for reverse
    mode); `n`, the realizations. The standard errors come from the spread of the
    per-realization quantities q_i and their derivatives: sd / sqrt(n) for a mean; for
    a root of a mean, J = sqrt(m), by the delta method on (m, dm) with their sample
    covariance (`docs/commands/design.md#standard-errors`). The moments are merged
    block by block with Chan's pairwise formulas.
    """

    value: float
    value_stderr: float
    derivative: object
    derivative_stderr: object
    n: int


def _column(moments: Moments, k: int) -> Moments:
    """The moments of column `k` of a sample of vectors."""
    return Moments(moments.count, moments.mean[k], moments.m2[k])


def estimate_with_grad(
    params: RocketParams, objective: str, study: Study, executor: AbstractExecutor | None = None
) -> Estimate:
    """`objective`, its gradient with respect to every float field (reverse mode) and
    both standard errors, as an `Estimate` (`executor`: as for `evaluate_objectives`).

    The gradient is a `RocketParams` whose fields hold d objective / d field; read one
    with `params.get_value(estimate.derivative, "nozzle.exit_radius")`.
    """
    column = _check_objective(objective)
    # a strongly typed index, as the job arrives on a Dask worker (one program for both)
    total = merged(_GradientJob(params=params, study=study, column=np.int64(column)), executor)
    q = Moments(study.n, total.q.mean[column], total.q.m2[column])
    gradient = total.pair.y
    covariance = total.pair.mean_covariance
    root = objective in _ROOT_OF_MEAN
    value, value_se, _, _ = from_moments(q, Moments(study.n, 0.0, 0.0), 0.0, root)
    leaves = [
        from_moments(q, Moments(study.n, dm, d_m2), cov, root)
        for dm, d_m2, cov in zip(
            *(jtu.tree_leaves(t) for t in (gradient.mean, gradient.m2, covariance)), strict=True
        )
    ]
    structure = jtu.tree_structure(gradient.mean)
    derivative = jtu.tree_unflatten(structure, [np.asarray(leaf[2]) for leaf in leaves])
    derivative_se = jtu.tree_unflatten(structure, [np.asarray(leaf[3]) for leaf in leaves])
    return Estimate(float(value), float(value_se), derivative, derivative_se, study.n)


def estimates_along(
    params: RocketParams,
    direction: RocketParams,
    study: Study,
    executor: AbstractExecutor | None = None,
) -> dict[str, Estimate]:
    """Every objective and its derivative along `direction` (forward mode), with
    standard errors: `{objective: Estimate}` (`executor`: as for `evaluate_objectives`).

    **Arguments:** `direction`: a tangent with the structure of `params`, e.g.
    `parameter_direction(params, "nozzle.exit_radius")`.
    """
    total = merged(_DirectionJob(params=params, study=study, tangent=direction), executor)
    q = Moments(study.n, total.q.mean, total.q.m2)
    d = Moments(study.n, total.pair.y.mean, total.pair.y.m2)
    covariance = total.pair.mean_covariance
    estimates = {}
    for k, name in enumerate(OBJECTIVES):
        value, value_se, derivative, derivative_se = from_moments(
            _column(q, k), _column(d, k), covariance[k], name in _ROOT_OF_MEAN
        )
        estimates[name] = Estimate(
            float(value), float(value_se), float(derivative), float(derivative_se), study.n
        )
    return estimates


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


def sensitivity(
    params: RocketParams,
    study: Study,
    objectives=tuple(OBJECTIVES),
    progress: AbstractProgressMeter | None = None,
    executor: AbstractExecutor | None = None,
) -> Sensitivity:
    """Elasticities of `objectives` to every physical parameter (one reverse pass each;
    `executor`: as for `evaluate_objectives`)."""
    names = physical_parameters(params)
    values = np.array([float(get_value(params, name)) for name in names])
    objective_values, gradients = [], []
    progress = NoProgressMeter() if progress is None else progress
    for objective in progress.open(objectives, label="sensitivity"):
        estimate = estimate_with_grad(params, objective, study, executor)
        objective_values.append(estimate.value)
        gradients.append(
            [float(np.asarray(get_value(estimate.derivative, name))) for name in names]
        )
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
