"""Controller gains tuned by Adam through the ensemble, and the grid scan that checks it.

`tune_control` minimises J of `_control` (`ControlObjective`) over x = ln(value) of the
tuned fields with `optax.adam` after `optax.clip_by_global_norm`, each iterate an
`evaluate_control`; `control_grid_scan` evaluates J on a grid on the same (common) keys.
See `docs/control.md#tuning`.

**Keys.** Common random numbers (default): every iteration flies the same realizations,
so J is a deterministic function of the gains, its iterates can be compared and a grid
scan on the same keys checks the optimiser. Fresh keys: iteration k flies realizations
drawn from `fold_in(PRNGKey(seed), FRESH_OFFSET + k)`, unbiased stochastic gradients.

**Hold-out.** `evaluate_holdout` flies the start and the result again on realizations
of another seed, which the tuning never saw: the tuning's own J at its result is
optimistic (it was chosen on those realizations), the hold-out's is not.

**Unstable realizations.** An iterate where a realization diverged (`ControlStudy`'s
`instability_tilt`) ends the tuning at the last stable iterate (`Tuning.stop_reason`)
instead of stepping on a NaN gradient.
"""

from __future__ import annotations

import dataclasses
import itertools
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax

from ..core._errors import ParameterError, check_range
from ..core._progress import AbstractProgressMeter, NoProgressMeter
from ..ensemble._executor import AbstractExecutor
from ..model._params import RocketParams
from ._control import (
    DEFAULT_FIELDS,
    ControlObjective,
    ControlStudy,
    check_fields,
    evaluate_control,
    log_values,
    resolve_mode,
)
from ._evaluation import Evaluation

KEYS = ("common", "fresh")
FRESH_OFFSET = 1_000_003
"""Fresh keys of iteration k fold `FRESH_OFFSET + k` into the seed's key."""
MAX_GRID_POINTS = 1000
"""The most points a grid scan may have."""
UPPER_BOUNDS = {"max_angle_deg": 30.0}
"""Largest values a tuned field may take (the controller's own limits)."""


class TuningOptions(eqx.Module):
    """How `tune_control` steps. **Fields:** `steps` (Adam steps, default 30), `learning_rate`
    (on x = ln value, default 0.2: about 20 % per step at first), `decay` (the learning rate falls
    exponentially to this fraction of itself over `steps`, default 0.1), `clip` (the
    largest global norm of dJ/dx, relative to |J| at the start, default 10),
    `keys` (`"common"` or `"fresh"`), `mode` (`MODES`), `patience` (stop after this many
    successive iterates whose every gradient component lies within 2 standard errors of
    0, default 2; 0: never)."""

    steps: int = 30
    learning_rate: float = 0.2
    decay: float = 0.1
    clip: float = 10.0
    keys: str = "common"
    mode: str = "auto"
    patience: int = 2

    def __check_init__(self):
        if not (isinstance(self.steps, int) and self.steps >= 0):
            raise ParameterError(f"steps = {self.steps!r}: it must be an integer >= 0")
        check_range("learning_rate", self.learning_rate, gt=0.0)
        check_range("decay", self.decay, gt=0.0, le=1.0)
        check_range("clip", self.clip, gt=0.0)
        if self.keys not in KEYS:
            raise ParameterError(f"keys {self.keys!r}: choose one of {', '.join(KEYS)}")
        resolve_mode(self.mode, 1)
        if not (isinstance(self.patience, int) and self.patience >= 0):
            raise ParameterError(f"patience = {self.patience!r}: it must be an integer >= 0")


@dataclasses.dataclass(frozen=True)
class Tuning:
    """The tuning's iterates and result.

    **Fields:** `fields`; `iterates`, one `Evaluation` per iterate (the first at the
    start); `result`, the index of the chosen iterate (common keys: the lowest J among
    the stable iterates; fresh keys: the last stable one); `stop_reason`; `mode` (the
    AD mode used); `objective` (the weights).
    """

    fields: tuple[str, ...]
    iterates: tuple[Evaluation, ...]
    result: int
    stop_reason: str
    mode: str
    objective: ControlObjective
    keys: str

    @property
    def best(self) -> Evaluation:
        return self.iterates[self.result]

    def params(self, params: RocketParams) -> RocketParams:
        """`params` with the tuned values of the result (checked)."""
        control = params.control
        for name, value in zip(self.fields, self.best.values, strict=True):
            control = dataclasses.replace(control, **{name: float(value)})
        return dataclasses.replace(params, control=control)


@dataclasses.dataclass(frozen=True)
class HoldOut:
    """The tuning's start and result on the realizations of another seed.

    **Fields:** `seed`; `start` and `result`, an `Evaluation` each (values only).
    """

    seed: int
    start: Evaluation
    result: Evaluation


def evaluate_holdout(
    params: RocketParams,
    tuning: Tuning,
    study: ControlStudy,
    seed: int,
    *,
    executor: AbstractExecutor | None = None,
) -> HoldOut:
    """J of `tuning`'s start and result on `study`, a `make_control_study` of the seed
    `seed` (not the tuning's), with the tuning's objective."""
    evaluations = [
        evaluate_control(
            params,
            study,
            tuning.objective,
            tuning.fields,
            np.log(evaluation.values),
            gradient=None,
            executor=executor,
        )
        for evaluation in (tuning.iterates[0], tuning.best)
    ]
    return HoldOut(int(seed), *evaluations)


def _bounds(fields) -> tuple[np.ndarray, np.ndarray]:
    high = np.array([math.log(UPPER_BOUNDS.get(name, math.inf)) for name in fields])
    return np.full(len(fields), -np.inf), high


def _within_noise(evaluation: Evaluation) -> bool:
    g, se = evaluation.gradient, evaluation.gradient_stderr
    return bool(np.all(np.abs(g) <= 2.0 * se))


def tune_control(
    params: RocketParams,
    study: ControlStudy,
    objective: ControlObjective | None = None,
    fields=DEFAULT_FIELDS,
    options: TuningOptions | None = None,
    *,
    progress: AbstractProgressMeter | None = None,
    executor: AbstractExecutor | None = None,
) -> Tuning:
    """Minimise J over ln(value) of `fields` with Adam (`optax.adam` after
    `optax.clip_by_global_norm`), from the values in `params` (e.g. the analytic design
    of `[control]`'s natural frequency and damping ratio).

    **Arguments:** `study` (`make_control_study`; its seed gives the common keys);
    `objective` (default `ControlObjective()`); `options` (`TuningOptions`);
    `progress`, `executor` as for the ensembles.

    **Returns:** a `Tuning`.
    """
    objective = ControlObjective() if objective is None else objective
    options = TuningOptions() if options is None else options
    fields = check_fields(params, fields)
    mode = resolve_mode(options.mode, len(fields))
    progress = NoProgressMeter() if progress is None else progress
    low, high = _bounds(fields)
    x = np.clip(log_values(params, fields), low, high)
    schedule = optax.exponential_decay(
        options.learning_rate, transition_steps=max(options.steps, 1), decay_rate=options.decay
    )
    iterates, quiet, stop_reason = [], 0, f"{options.steps} steps done"
    optimiser = state = None
    root = study.realizations.root_key
    for k in progress.open(range(options.steps + 1), label="tune control"):
        keyed = study
        if options.keys == "fresh":
            keyed = study.with_keys(jax.random.fold_in(root, FRESH_OFFSET + k))
        evaluation = evaluate_control(
            params, keyed, objective, fields, x, gradient=mode, executor=executor
        )
        if evaluation.unstable:
            stop_reason = (
                f"iterate {k}: {len(evaluation.unstable)} realization(s) diverged "
                f"(first: realization {evaluation.unstable[0][0]} at "
                f"{evaluation.unstable[0][1]:.3f} s); stopped at the last stable iterate"
            )
            iterates.append(evaluation)
            break
        iterates.append(evaluation)
        quiet = quiet + 1 if _within_noise(evaluation) else 0
        if options.patience and quiet >= options.patience:
            stop_reason = (
                f"iterate {k}: the gradient was within 2 standard errors of 0 for "
                f"{options.patience} successive iterates"
            )
            break
        if k == options.steps:
            break
        if optimiser is None:
            clip = options.clip * max(abs(evaluation.objective), 1e-300)
            optimiser = optax.chain(optax.clip_by_global_norm(clip), optax.adam(schedule))
            state = optimiser.init(jnp.asarray(x))
        updates, state = optimiser.update(jnp.asarray(evaluation.gradient), state)
        x = np.clip(np.asarray(optax.apply_updates(jnp.asarray(x), updates)), low, high)
    stable = [k for k, e in enumerate(iterates) if not e.unstable]
    if not stable:
        raise ParameterError(
            f"the starting gains are unstable: {len(iterates[0].unstable)} realization(s) "
            f"diverged (first: realization {iterates[0].unstable[0][0]} at "
            f"{iterates[0].unstable[0][1]:.3f} s); start from stabilising gains",
            field="control",
        )
    if options.keys == "common":
        result = min(stable, key=lambda k: iterates[k].objective)
    else:
        result = stable[-1]
    return Tuning(fields, tuple(iterates), result, stop_reason, mode, objective, options.keys)


# ------------------------------------------------------------------- the grid check


@dataclasses.dataclass(frozen=True)
class GridScan:
    """J on the Cartesian grid of `axes` (one array of values per tuned field).

    **Fields:** `fields`, `axes`, `objective` and `objective_stderr` (shape of the grid),
    `unstable` (the number of diverged realizations at each point).
    """

    fields: tuple[str, ...]
    axes: tuple[np.ndarray, ...]
    objective: np.ndarray
    objective_stderr: np.ndarray
    unstable: np.ndarray

    def best(self) -> tuple[tuple[float, ...], float]:
        """(values, J) of the stable grid point of lowest J."""
        masked = np.where(self.unstable == 0, self.objective, np.inf)
        index = np.unravel_index(np.argmin(masked), masked.shape)
        return tuple(float(a[i]) for a, i in zip(self.axes, index, strict=True)), float(
            masked[index]
        )


def grid_axes(params: RocketParams, fields, points: int, span: float) -> tuple[np.ndarray, ...]:
    """`points` values per field, log-spaced from value / `span` to value x `span`
    around the values in `params` (within `UPPER_BOUNDS`)."""
    if not (isinstance(points, int) and points >= 2):
        raise ParameterError(f"grid points = {points!r}: it must be an integer >= 2")
    check_range("grid span", span, gt=1.0)
    if points ** len(fields) > MAX_GRID_POINTS:
        raise ParameterError(
            f"grid points = {points} for {len(fields)} fields is {points ** len(fields)} "
            f"evaluations; at most {MAX_GRID_POINTS}"
        )
    x0 = log_values(params, fields)
    _, high = _bounds(fields)
    offsets = np.linspace(-math.log(span), math.log(span), points)
    return tuple(np.exp(np.minimum(x + offsets, h)) for x, h in zip(x0, high, strict=True))


def control_grid_scan(
    params: RocketParams,
    study: ControlStudy,
    objective: ControlObjective,
    fields,
    axes,
    *,
    progress: AbstractProgressMeter | None = None,
    executor: AbstractExecutor | None = None,
) -> GridScan:
    """J at every point of the grid `axes` on the study's (common) keys."""
    fields = check_fields(params, fields)
    axes = tuple(np.asarray(a, dtype=float) for a in axes)
    shape = tuple(a.size for a in axes)
    values, errors, unstable = np.empty(shape), np.empty(shape), np.zeros(shape, dtype=int)
    progress = NoProgressMeter() if progress is None else progress
    points = list(itertools.product(*(range(s) for s in shape)))
    for index in progress.open(points, label="grid scan"):
        x = np.log([a[i] for a, i in zip(axes, index, strict=True)])
        e = evaluate_control(params, study, objective, fields, x, gradient=None, executor=executor)
        values[index], errors[index], unstable[index] = (
            e.objective,
            e.objective_stderr,
            len(e.unstable),
        )
    return GridScan(fields, axes, values, errors, unstable)
