"""The gimbal authority budget: the angle and rate each disturbance source needs, alone
and all together, at a stated confidence (`docs/control.md#authority-budget`).

**Sources** (`SOURCES`), each taken from the configuration as given: `side_loads` (the
random nozzle side load), `misalignment` (`vehicle.thrust_misalignment_deg` and its
azimuth), `cg_offset` (`vehicle.cg_offset_y`, `cg_offset_z`), `wind` (the mean wind and
the turbulence), `sensor_noise` (`control.attitude_noise_deg`, `rate_noise_deg_s`) and
`dispersions` (the dispersed parameters that belong to no other source; a dispersed
field of a source, such as the misalignment's azimuth, goes with its source). A source
the configuration lacks is left out.

**Runs.** The baseline flies every source off; each source alone flies the baseline with
that source on; the combined run flies them all. Every run flies the same realizations
(common keys: the side loads, the sensor noise and the gusts come from their own streams
of each realization's key, and a dispersion's draws from its field names, so a source's
numbers do not depend on which others are on). A run without a random source (no side
loads, no noise, no gusts, no dispersion) is the same for every realization and flies
one.

**Sizing.** Per realization, the peak over every RK4 step of the angle the PD law
demands before the position limit (arcsin of the largest |u| over the axes, or of |u|
with `limit_shape = "conical"`: the cone the limit bounds) and of the rate the actuator
lag asks for ((command - delta) / tau: the largest over the axes, or the resultant),
flown with the position limit at 30 degrees (hard) and the rate limit at
`UNLIMITED_RATE_DEG_S`, so that neither acts below the peak (`design._authority`). The
need for P(saturation) <= p is the 1 - p quantile of those peaks; the sizing figure is
the upper end of its distribution-free interval at the stated confidence
(`core._intervals.quantile_interval`; N >= 1228 gives one at p = 0.3 % and 95 %), the
point estimate beside it. The sources' needs add in a worst-case budget (their sum) and
in a root-sum-square; the combined run is the reference both are judged against. Each
source's share is its need over the sum of the sources' needs; the margin is the
configured limit less the combined need.
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ..core._errors import ParameterError, check_range
from ..core._intervals import quantile_interval
from ..core._progress import AbstractProgressMeter, NoProgressMeter
from ..ensemble._executor import AbstractExecutor
from ..ensemble._realizations import Realizations
from ..integrate._flight import fly_observed
from ..integrate._grid import step_count
from ..integrate._observers import AbstractObserver
from ..model._control import GimbalControl, attitude_error, launch_direction
from ..model._dispersion import Dispersion, check_fields
from ..model._fields import get_value
from ..model._params import Launch, RocketParams
from ..model._side_force import ConstantSideForce
from ..model._state import body_axes
from ._authority import UNLIMITED_DEG, unlimited
from ._study import AbstractStudy, AbstractStudyJob, per_realization

SOURCES = ("side_loads", "misalignment", "cg_offset", "wind", "sensor_noise", "dispersions")
"""The budget's sources, in the order of its tables."""
SOURCE_FIELDS = {
    "misalignment": ("vehicle.thrust_misalignment_deg", "vehicle.thrust_misalignment_azimuth_deg"),
    "cg_offset": ("vehicle.cg_offset_y", "vehicle.cg_offset_z"),
    "sensor_noise": ("control.attitude_noise_deg", "control.rate_noise_deg_s"),
}
"""The parameters that switch a source on (`wind`: the `wind` and `turbulence` sections)."""
PROBABILITY = 0.003
"""Default P(saturation) the budget sizes for."""
CONFIDENCE = 0.95
"""Default confidence of the sizing figure."""
UNLIMITED_RATE_DEG_S = 1.0e4
"""The rate limit [deg/s] the budget flies with (above any rate a lag of 30 degrees of
command asks of an actuator slower than 3 ms)."""
_DEG = 180.0 / np.pi


class DemandPeaks(AbstractObserver):
    """The running peaks of one flight's demand: the sine size |u| the PD law demands
    before the position limit and the rate the lag asks for (module docstring; largest
    over the axes, or resultants with `limit_shape = "conical"`)."""

    control: GimbalControl
    launch: Launch

    def init(self, start):
        return jnp.zeros(2, dtype=start.state.position.dtype)

    def update(self, accumulator, step, carry, force):
        control, state = self.control, carry.state
        error = attitude_error(body_axes(state), launch_direction(self.launch))
        demand = control.demand_in_effect(error, state.omega, state.held)
        rate = control.rate_demand(state.gimbal, control.limited(demand))
        seen = jnp.stack([jnp.max(control.sizes(demand)), jnp.max(control.sizes(rate))])
        return jnp.maximum(accumulator, seen)

    def peaks(self, accumulator) -> Float[Array, "2"]:
        """(peak angle [deg], capped at 30 where the command stops; peak rate [deg/s])."""
        angle = jnp.arcsin(jnp.minimum(accumulator[0], 0.5))
        return _DEG * jnp.stack([angle, accumulator[1]])


class BudgetStudy(AbstractStudy):
    """The realizations one budget run flies.

    **Fields:** `realizations`, `dt` [s], `dispersion` (the run's dispersed fields, or
    `None`) and, static, `n_steps` and `side_loads` (whether the side loads fly; off,
    each realization keeps its key for the noise and the gusts).
    """

    realizations: Realizations
    dt: Array
    dispersion: Dispersion | None
    n_steps: int = eqx.field(static=True)
    side_loads: bool = eqx.field(static=True, default=True)

    def outcome(self, params: RocketParams, index) -> Float[Array, "2"]:
        if self.dispersion is not None:
            params = self.dispersion.realization(params, self.realizations.root_key, index)
        side_force = self.realizations.side_force(index)
        if not self.side_loads:
            side_force = ConstantSideForce(jnp.zeros(2), key=side_force.key)
        observer = DemandPeaks(params.control, params.launch)
        _, (accumulator,) = fly_observed(params, side_force, self.dt, self.n_steps, (observer,))
        return observer.peaks(accumulator)


@eqx.filter_jit
def _block_peaks(params, study: BudgetStudy, first):
    indices, valid = study.realizations.block_indices(first)
    return jax.vmap(lambda i: study.outcome(params, i))(indices), valid


class _BudgetJob(AbstractStudyJob):
    params: RocketParams
    study: BudgetStudy

    def block(self, first):
        return _block_peaks(self.params, self.study, first)


@dataclasses.dataclass(frozen=True)
class Need:
    """One run's need for one quantity (angle [deg] or rate [deg/s]).

    **Fields:** `point` (the 1 - p quantile of the peaks), `lower` and `upper` (its
    interval at the confidence; `None` where N cannot give an end; both the value for a
    run without a random source), `mean` and `max` of the peaks.
    """

    point: float
    lower: float | None
    upper: float | None
    mean: float
    max: float

    @classmethod
    def of(cls, peaks, quantile: float, confidence: float, deterministic: bool) -> Need:
        peaks = np.asarray(peaks, dtype=float)
        if deterministic:
            value = float(peaks[0])
            return cls(value, value, value, value, value)
        interval = quantile_interval(peaks, quantile, confidence)
        return cls(
            interval["value"], interval["lower"], interval["upper"], peaks.mean(), peaks.max()
        )

    @property
    def sizing(self) -> float | None:
        """The sizing figure: the interval's upper end (`None` where N cannot give it)."""
        return self.upper


@dataclasses.dataclass(frozen=True)
class BudgetRun:
    """One run of the budget: `name` (`"baseline"`, a source, or `"combined"`), the
    `sources` on, `deterministic` (no random source: one realization flown), `n`
    (realizations flown), `angle` and `rate` (`Need`s), `capped` (realizations whose
    command reached the 30-degree cap: the angle is a lower bound once they reach the
    quantile) and `nonfinite` (realizations with a NaN peak, left out)."""

    name: str
    sources: tuple[str, ...]
    deterministic: bool
    n: int
    angle: Need
    rate: Need
    capped: int
    nonfinite: int


@dataclasses.dataclass(frozen=True)
class AuthorityBudget:
    """The budget (module docstring).

    **Fields:** `runs` (`BudgetRun`s: the baseline, each source alone in `SOURCES`
    order, the combined run), `probability`, `confidence`, `angle_limit_deg` and
    `rate_limit_deg_s` (the configured limits), `lagged` (whether the actuator has a lag:
    without one the rate is not sized).
    """

    runs: tuple[BudgetRun, ...]
    probability: float
    confidence: float
    angle_limit_deg: float
    rate_limit_deg_s: float
    lagged: bool

    def run(self, name: str) -> BudgetRun:
        """The run called `name`."""
        return next(r for r in self.runs if r.name == name)

    @property
    def sources(self) -> tuple[BudgetRun, ...]:
        """Each source's run alone."""
        return tuple(r for r in self.runs if r.name in SOURCES)

    def total(self, quantity: str, how: str) -> float | None:
        """The sources' needs of `quantity` (`"angle"`, `"rate"`) added: `how` =
        `"sum"` or `"rss"` (root-sum-square) of the sizing figures; `None` if one is."""
        values = [getattr(r, quantity).sizing for r in self.sources]
        if not values or any(v is None for v in values):
            return None
        values = np.asarray(values, dtype=float)
        return float(values.sum() if how == "sum" else np.sqrt(np.sum(values**2)))

    def shares(self, quantity: str) -> dict[str, float | None]:
        """Each source's sizing figure over the sum of them."""
        total = self.total(quantity, "sum")
        return {
            r.name: None if total in (None, 0.0) else getattr(r, quantity).sizing / total
            for r in self.sources
        }

    def margin(self, quantity: str) -> float | None:
        """The configured limit less the combined sizing figure."""
        need = getattr(self.run("combined"), quantity).sizing
        limit = self.angle_limit_deg if quantity == "angle" else self.rate_limit_deg_s
        return None if need is None else limit - need


def configured_sources(params: RocketParams, dispersion: Dispersion | None, side_loads=True):
    """The `SOURCES` that `params` (and `dispersion`, and `side_loads`) have."""
    found = []
    for source in SOURCES:
        if source == "side_loads":
            on = side_loads
        elif source == "wind":
            on = params.wind is not None or params.turbulence is not None
        elif source == "dispersions":
            on = bool(_owned(dispersion, "dispersions"))
        else:
            on = any(_is_set(params, name) for name in SOURCE_FIELDS[source])
        if on:
            found.append(source)
    return tuple(found)


def _is_set(params: RocketParams, name: str) -> bool:
    section = name.partition(".")[0]
    return getattr(params, section) is not None and get_value(params, name) is not None


def owner(name: str) -> str:
    """The source a dispersed field `name` belongs to."""
    if name.startswith(("wind.", "turbulence.")):
        return "wind"
    for source, fields in SOURCE_FIELDS.items():
        if name in fields:
            return source
    return "dispersions"


def _owned(dispersion: Dispersion | None, *sources: str) -> tuple[int, ...]:
    if dispersion is None:
        return ()
    return tuple(k for k, name in enumerate(dispersion.fields) if owner(name) in sources)


def with_sources(params: RocketParams, sources) -> RocketParams:
    """`params` with every source not in `sources` off (`None`)."""
    vehicle, control = params.vehicle, params.control
    off = {}
    for source in ("misalignment", "cg_offset"):
        if source not in sources:
            names = [n.partition(".")[2] for n in SOURCE_FIELDS[source]]
            vehicle = dataclasses.replace(vehicle, **dict.fromkeys(names))
    if "sensor_noise" not in sources:
        control = dataclasses.replace(control, attitude_noise_deg=None, rate_noise_deg_s=None)
    if "wind" not in sources:
        off = {"wind": None, "turbulence": None}
    return dataclasses.replace(params, vehicle=vehicle, control=control, **off)


def _run_dispersion(dispersion: Dispersion | None, sources) -> Dispersion | None:
    kept = _owned(dispersion, *sources)
    if not kept:
        return None
    return Dispersion(
        tuple(dispersion.fields[k] for k in kept),
        tuple(dispersion.distributions[k] for k in kept),
    )


def _random(sources, dispersion: Dispersion | None, params: RocketParams) -> bool:
    """Whether a run of `params` (its sources off already) differs between realizations."""
    return (
        "side_loads" in sources
        or params.control.noisy
        or params.turbulence is not None
        or dispersion is not None
    )


def budget_run(
    params: RocketParams,
    realizations: Realizations,
    dt,
    n_steps: int,
    name: str,
    sources: tuple[str, ...],
    dispersion: Dispersion | None,
    quantile: float,
    confidence: float,
    executor: AbstractExecutor | None = None,
) -> BudgetRun:
    """One `BudgetRun`: `params` (limits raised) with `sources` on."""
    config = with_sources(params, sources)
    run_dispersion = _run_dispersion(dispersion, sources)
    deterministic = not _random(sources, run_dispersion, config)
    if deterministic:
        realizations = Realizations(
            realizations.side_load, realizations.root_key, jnp.asarray(1), 1
        )
    study = BudgetStudy(
        realizations=realizations,
        dt=jnp.asarray(dt, float),
        dispersion=run_dispersion,
        n_steps=n_steps,
        side_loads="side_loads" in sources,
    )
    (peaks,) = per_realization(_BudgetJob(params=config, study=study), executor)
    finite = np.all(np.isfinite(peaks), axis=1)
    usable = peaks[finite]
    if not usable.shape[0]:
        raise ParameterError(f"budget run {name!r}: every realization gave a NaN peak")
    return BudgetRun(
        name=name,
        sources=tuple(sources),
        deterministic=deterministic,
        n=int(peaks.shape[0]),
        angle=Need.of(usable[:, 0], quantile, confidence, deterministic),
        rate=Need.of(usable[:, 1], quantile, confidence, deterministic),
        capped=int(np.sum(usable[:, 0] >= UNLIMITED_DEG * (1.0 - 1e-12))),
        nonfinite=int(np.sum(~finite)),
    )


def authority_budget(
    params: RocketParams,
    realizations: Realizations,
    grid,
    *,
    dispersion: Dispersion | None = None,
    side_loads: bool = True,
    probability: float = PROBABILITY,
    confidence: float = CONFIDENCE,
    progress: AbstractProgressMeter | None = None,
    executor: AbstractExecutor | None = None,
) -> AuthorityBudget:
    """The `AuthorityBudget` of `params` (with a `[control]`).

    **Arguments:**

    - `params`: `RocketParams` with a controller and the sources configured.
    - `realizations`: the `Realizations` every run flies (their side-load model, seed,
      n and block).
    - `grid`: the `TimeGrid` to T (every step observed; `save_every` unused).
    - `dispersion`: a `Dispersion`, or `None`.
    - `side_loads`: whether the side loads are a source (default `True`).
    - `probability`: P(saturation) sized for (default 0.3 %); `confidence` (default 95 %).
    - `progress`, `executor`: a progress meter over the runs; where the blocks run.

    **Returns:** an `AuthorityBudget`.
    """
    check_range("probability", probability, gt=0.0, lt=1.0)
    check_range("confidence", confidence, gt=0.0, lt=1.0)
    raised = unlimited(params)
    raised = dataclasses.replace(
        raised, control=dataclasses.replace(raised.control, max_rate_deg_s=UNLIMITED_RATE_DEG_S)
    )
    if dispersion is not None and dispersion.size:
        check_fields(dispersion, params)
        draws = dispersion.sample_of_key(params, realizations.root_key, realizations.n)
        dispersion.check(params, draws)  # every draw, before any flight
    else:
        dispersion = None
    sources = configured_sources(params, dispersion, side_loads)
    runs = [("baseline", ())] + [(s, (s,)) for s in sources] + [("combined", sources)]
    progress = NoProgressMeter() if progress is None else progress
    n_steps = step_count(grid.dt, grid.t_final, 1)
    done = tuple(
        budget_run(
            raised,
            realizations,
            grid.dt,
            n_steps,
            name,
            on,
            dispersion,
            1.0 - probability,
            confidence,
            executor,
        )
        for name, on in progress.open(runs, label="budget")
    )
    control = params.control
    return AuthorityBudget(
        runs=done,
        probability=float(probability),
        confidence=float(confidence),
        angle_limit_deg=float(control.max_angle_deg),
        rate_limit_deg_s=float(control.max_rate_deg_s),
        lagged=bool(float(control.actuator_time_constant) > 0.0),
    )
