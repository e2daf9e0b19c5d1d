"""Dispersions: uncertain scalar parameters, one draw per realization (`docs/dispersion.md`).

A `Dispersion` maps parameter names (`section.field`, as `--set` takes them) to
distributions. Realization i of an ensemble flies the nominal `RocketParams` with each
dispersed field replaced by its own draw.

**Distributions** (each a field of the parameter's unit; `None` means the nominal value):

- `Normal(std, mean=None)`: mean + std z.
- `TruncatedNormal(std, low, high, mean=None)`: the normal conditioned on [low, high].
- `Uniform(low, high)`.
- `LogNormal(sigma, median=None)`: median exp(sigma z).

**Keys (common random numbers).** The draws come from a stream of their own, never from
the side-load keys `fold_in(PRNGKey(seed), i)`: the stream's root is the Threefry hash of
the counter (1, 0) under the seed's key, and `fold_in` hashes (0, i), so no realization key
can equal it (Threefry is a bijection for a fixed key). Field `name` uses
`fold_in(root, crc32(name))`, realization i of it `fold_in(that, i)`: realization i sees
the same side-load numbers with dispersions on or off, and the same draw of a field
whatever other fields are dispersed.

**Checks.** `Dispersion.check(params, samples)` runs every parameter range check and the
propellant check on all draws at once and raises `ParameterError` naming the first bad
realization, its draws and their distributions.
"""

from __future__ import annotations

import abc
import bisect
import zlib
from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ..core._errors import ParameterError, as_float, check_range, concrete_float, optional_float
from . import _kernels as kernels
from ._fields import get_value, with_value
from ._gasdynamics import nozzle_mass_flow
from ._params import RocketParams, check_propellant

CLOSURE_SECTIONS = ("nozzle", "chamber", "separation", "atmosphere")
"""Sections whose fields change the side-load closure and the nozzle exit state."""
TRUNCATION_LIMIT = 5.0
"""Most standard deviations a truncated normal's whole range may lie from its mean (the
inverse-CDF draws lose precision in the far tail)."""


def _text(value) -> str:
    return f"{float(np.asarray(value)):.6g}"


class AbstractDistribution(eqx.Module):
    """The law of one dispersed parameter; `nominal` is the parameter's nominal value."""

    name: ClassVar[str]

    @abc.abstractmethod
    def draw(self, key, nominal) -> Float[Array, ""]:
        """One draw from the raw Threefry key `key`."""

    @abc.abstractmethod
    def settings(self) -> dict[str, float]:
        """The distribution's numbers by name, those given only (for summaries and TOML)."""

    def check_nominal(self, name: str, nominal: float) -> None:
        """Raise `ParameterError` if the law cannot be drawn around the parameter's
        nominal value `nominal` (default: anything goes)."""
        del name, nominal

    def describe(self) -> str:
        """E.g. `normal(std=12)`."""
        numbers = ", ".join(f"{k}={_text(v)}" for k, v in self.settings().items())
        return f"{self.name}({numbers})"


class Normal(AbstractDistribution):
    """Normal: `mean` (default the nominal value) + `std` z; `std` > 0 in the field's unit."""

    name: ClassVar[str] = "normal"
    std: jax.Array = eqx.field(converter=as_float)
    mean: jax.Array | None = eqx.field(default=None, converter=optional_float)

    def __check_init__(self):
        check_range("normal std", self.std, gt=0.0)
        if self.mean is not None:
            check_range("normal mean", self.mean)

    def draw(self, key, nominal):
        centre = nominal if self.mean is None else self.mean
        return centre + self.std * kernels.normal(key, 1)[0]

    def settings(self):
        return {"std": self.std} | ({} if self.mean is None else {"mean": self.mean})


class TruncatedNormal(AbstractDistribution):
    """The normal of `mean` (default nominal) and `std`, conditioned on [`low`, `high`]."""

    name: ClassVar[str] = "truncnormal"
    std: jax.Array = eqx.field(converter=as_float)
    low: jax.Array = eqx.field(converter=as_float)
    high: jax.Array = eqx.field(converter=as_float)
    mean: jax.Array | None = eqx.field(default=None, converter=optional_float)

    def __check_init__(self):
        check_range("truncnormal std", self.std, gt=0.0)
        check_range("truncnormal low", self.low)
        check_range("truncnormal high", self.high, gt=concrete_float(self.low))
        if self.mean is not None:
            check_range("truncnormal mean", self.mean)

    def draw(self, key, nominal):
        centre = nominal if self.mean is None else self.mean
        lower, upper = (self.low - centre) / self.std, (self.high - centre) / self.std
        z = jax.random.truncated_normal(key, lower, upper, dtype=jnp.asarray(self.std).dtype)
        return jnp.clip(centre + self.std * z, self.low, self.high)

    def check_nominal(self, name: str, nominal: float) -> None:
        centre = nominal if self.mean is None else float(self.mean)
        std = float(self.std)
        lower, upper = (float(self.low) - centre) / std, (float(self.high) - centre) / std
        if lower > TRUNCATION_LIMIT or upper < -TRUNCATION_LIMIT:
            raise ParameterError(
                f"dispersion {name!r}: {self.describe()} keeps only the tail beyond "
                f"{TRUNCATION_LIMIT:g} std of the mean {centre:g}, where the draws lose their "
                "precision; use uniform for such a range"
            )

    def settings(self):
        given = {"std": self.std, "low": self.low, "high": self.high}
        return given | ({} if self.mean is None else {"mean": self.mean})


class Uniform(AbstractDistribution):
    """Uniform on [`low`, `high`)."""

    name: ClassVar[str] = "uniform"
    low: jax.Array = eqx.field(converter=as_float)
    high: jax.Array = eqx.field(converter=as_float)

    def __check_init__(self):
        check_range("uniform low", self.low)
        check_range("uniform high", self.high, gt=concrete_float(self.low))

    def draw(self, key, nominal):
        del nominal
        u = jax.random.uniform(key, dtype=jnp.asarray(self.low).dtype)
        return self.low + (self.high - self.low) * u

    def settings(self):
        return {"low": self.low, "high": self.high}


class LogNormal(AbstractDistribution):
    """Log-normal: `median` (default nominal) exp(`sigma` z); `sigma` > 0 is the std of
    the logarithm."""

    name: ClassVar[str] = "lognormal"
    sigma: jax.Array = eqx.field(converter=as_float)
    median: jax.Array | None = eqx.field(default=None, converter=optional_float)

    def __check_init__(self):
        check_range("lognormal sigma", self.sigma, gt=0.0)
        if self.median is not None:
            check_range("lognormal median", self.median, gt=0.0)

    def draw(self, key, nominal):
        centre = nominal if self.median is None else self.median
        return centre * jnp.exp(self.sigma * kernels.normal(key, 1)[0])

    def check_nominal(self, name: str, nominal: float) -> None:
        if self.median is None and not nominal > 0.0:
            raise ParameterError(
                f"dispersion {name!r}: lognormal needs a median > 0; the nominal value is "
                f"{nominal:g}: give the median"
            )

    def settings(self):
        return {"sigma": self.sigma} | ({} if self.median is None else {"median": self.median})


DISTRIBUTIONS: dict[str, type[AbstractDistribution]] = {
    cls.name: cls for cls in (Normal, TruncatedNormal, Uniform, LogNormal)
}
"""The distributions by name (parameter files and `--disperse`)."""


def dispersion_root(root_key) -> jax.Array:
    """The root of the dispersion stream: Threefry of the counter (1, 0) under `root_key`
    (module docstring: never a realization's side-load key)."""
    high, low = kernels.threefry2x32(
        kernels.raw_key(root_key), jnp.ones((), jnp.uint32), jnp.zeros((), jnp.uint32)
    )
    return kernels.components(high, low)


def field_id(name: str) -> int:
    """The 32-bit number a field's draws fold in: crc32 of its name."""
    return zlib.crc32(name.encode())


class Dispersion(eqx.Module):
    """Dispersed parameters and their distributions (module docstring).

    **Fields:** `fields` (static: parameter names `section.field`, unique) and
    `distributions` (one `AbstractDistribution` each).
    """

    fields: tuple[str, ...] = eqx.field(static=True, converter=tuple)
    distributions: tuple[AbstractDistribution, ...] = eqx.field(converter=tuple)

    def __check_init__(self):
        if len(self.fields) != len(self.distributions):
            raise ParameterError("a Dispersion needs one distribution per field")
        if len(set(self.fields)) != len(self.fields):
            raise ParameterError(f"dispersion fields {list(self.fields)} repeat a field")
        for distribution in self.distributions:
            if not isinstance(distribution, AbstractDistribution):
                raise ParameterError(f"{distribution!r} is not a distribution")

    @property
    def size(self) -> int:
        """Number of dispersed fields."""
        return len(self.fields)

    def items(self):
        return zip(self.fields, self.distributions, strict=True)

    def changes_closure(self) -> bool:
        """Whether a draw changes the side-load closure and the nozzle exit state."""
        return any(name.partition(".")[0] in CLOSURE_SECTIONS for name in self.fields)

    def nominal(self, params: RocketParams) -> jax.Array:
        """The nominal values (K,) of the dispersed fields (raises for an unknown field)."""
        return jnp.stack([jnp.asarray(get_value(params, name), float) for name in self.fields])

    def draw(self, root_key, index, nominal) -> Float[Array, " k"]:
        """The draws (K,) of realization `index` (module docstring for the keys)."""
        root = dispersion_root(root_key)
        values = []
        for k, (name, distribution) in enumerate(self.items()):
            key = kernels.fold_in(kernels.fold_in(root, field_id(name)), index)
            values.append(distribution.draw(key, nominal[k]))
        return jnp.stack(values)

    def realization(self, params: RocketParams, root_key, index) -> RocketParams:
        """`params` with the draws of realization `index` under `root_key` (traceable;
        check the draws beforehand with `check`)."""
        return self.apply(params, self.draw(root_key, index, self.nominal(params)))

    def apply(self, params: RocketParams, values) -> RocketParams:
        """`params` with field k set to `values[k]` (no range checks: works under `jit`;
        check the draws beforehand with `check`)."""
        for k, name in enumerate(self.fields):
            section, _, field = name.partition(".")
            params = eqx.tree_at(
                lambda p, s=section, f=field: getattr(getattr(p, s), f), params, values[k]
            )
        return params

    def sample(self, params: RocketParams, seed: int, n: int) -> np.ndarray:
        """The draws (n, K) of realizations 0..n-1 of root seed `seed`, as float64."""
        return self.sample_of_key(params, jax.random.PRNGKey(seed), n)

    def sample_of_key(self, params: RocketParams, root_key, n: int) -> np.ndarray:
        """`sample` under the root key `root_key` (`jax.random.PRNGKey(seed)`)."""
        if not self.fields:
            return np.zeros((n, 0))
        nominal = self.nominal(params)
        return np.asarray(_sample(self, root_key, nominal, jnp.arange(n, dtype=jnp.uint32)))

    def check(self, params: RocketParams, samples: np.ndarray) -> None:
        """Raise `ParameterError` unless every realization's draws pass the parameter
        checks; the message names the first bad realization."""
        n = samples.shape[0]
        if not self.fields or n == 0 or self._passes(params, samples):
            return
        first_bad = bisect.bisect_left(
            range(n), True, key=lambda m: not self._passes(params, samples[: m + 1])
        )
        self._explain(params, first_bad, samples[first_bad])

    def _passes(self, params, samples) -> bool:
        try:
            self._with_draws(params, samples)
        except ParameterError:
            return False
        return True

    def _with_draws(self, params, values) -> RocketParams:
        """`params` with the draws (rows of `values`, or one row), checked."""
        for k, name in enumerate(self.fields):
            params = with_value(params, name, np.asarray(values)[..., k])
        check_propellant(params, nozzle_mass_flow(params.nozzle, params.chamber))
        return params

    def _explain(self, params, index: int, values) -> None:
        draws = ", ".join(
            f"{name} = {values[k]:.6g} from {distribution.describe()}"
            for k, (name, distribution) in enumerate(self.items())
        )
        try:
            self._with_draws(params, values)
        except ParameterError as error:
            message = f"dispersion: realization {index} draws {draws}: {error}"
            raise ParameterError(message) from None

    def as_table(self) -> dict:
        """`{field: {"distribution": name, number: value}}`, as in a parameter file."""
        return {
            name: {"distribution": d.name}
            | {k: float(np.asarray(v)) for k, v in d.settings().items()}
            for name, d in self.items()
        }


@eqx.filter_jit
def _sample(dispersion: Dispersion, key, nominal, indices):
    return jax.vmap(lambda i: dispersion.draw(key, i, nominal))(indices)


def merged(first: Dispersion | None, second: Dispersion | None) -> Dispersion | None:
    """`first` with the fields of `second` added or replaced (command line over file)."""
    if first is None or second is None:
        return second if first is None else first
    table = dict(first.items()) | dict(second.items())
    return Dispersion(tuple(table), tuple(table.values()))


def check_fields(dispersion: Dispersion, params: RocketParams) -> None:
    """Raise `ParameterError` for a dispersed name that is not a scalar parameter, is
    unset (None), or whose distribution cannot be drawn around its nominal value."""
    for name, distribution in dispersion.items():
        value = get_value(params, name)
        if value is None:
            raise ParameterError(
                f"dispersion {name!r}: the parameter is unset (None); set it (--set or the "
                "parameter file) before dispersing it"
            )
        distribution.check_nominal(name, float(np.asarray(value)))
