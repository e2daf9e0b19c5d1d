"""Spatial side-load models: how one instantaneous load is drawn from standard normal
numbers (Sec. III, Eqs. 37-45).

`Line(segments=64)`: N displacements s_j (independent Gaussians, Eqs. 39-42) at
phi_j = j dphi, and, by the single-realization form of Eq. 45,
F_sy = R (P_i - P_a) sum_j s_j cos(phi_j) dphi, F_sz = R (P_i - P_a) sum_j s_j sin(phi_j) dphi.
Convention: cos goes with F_sy (F_sy = A cos phi, Sec. III B); Eqs. 43-44 pair sin with
F_sy, which changes nothing statistically. `Direct()`: (F_sy, F_sz) drawn directly as two
independent N(0, sigma^2) (sigma of `closure`), the same distribution at O(1) cost.
`Off()`: no side load.

**Departure from the paper's Eq. 42** (`docs/model.md#discrete-separation-line`): a
discrete line of N segments gives each segment displacement the variance sigma_s^2 / dphi,
dphi = 2 pi / N, the discretisation of the delta-correlated line of Eq. 40; with variance
sigma_s^2 per segment (Eq. 42 read literally) the load would shrink like 1/sqrt(N) and
disagree with Eq. 48.
"""

from __future__ import annotations

import abc
import math

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float, PRNGKeyArray

from ..core._errors import ParameterError
from . import _kernels as kernels
from ._closure import SideLoadClosure, load_scale


class AbstractSpatialModel(eqx.Module):
    """How one instantaneous side load is built from `inputs` standard-normal numbers."""

    @property
    @abc.abstractmethod
    def inputs(self) -> int:
        """How many standard-normal numbers one load draws."""

    @abc.abstractmethod
    def force(self, xi, radius, jump, interaction_length) -> Float[Array, "2"]:
        """(F_sy, F_sz) [N] from the draws `xi` (`inputs`,), the separation radius R [m],
        the pressure jump P_i - P_a [Pa] and sigma_s = L_s [m]."""


class Direct(AbstractSpatialModel):
    """(F_sy, F_sz) = sqrt(pi) sigma_s R (P_i - P_a) (xi_1, xi_2): O(1) per draw."""

    @property
    def inputs(self) -> int:
        return 2

    def force(self, xi, radius, jump, interaction_length):
        return load_scale(radius, jump, interaction_length) * xi


class Line(AbstractSpatialModel):
    """An explicit random separation line of `segments` azimuthal segments (Eqs. 37-45)."""

    segments: int = eqx.field(static=True, default=64)

    def __check_init__(self):
        if not (isinstance(self.segments, int) and self.segments >= 3):
            raise ParameterError(
                f"Line.segments = {self.segments!r} is not allowed: it must be an integer >= 3"
            )

    @property
    def inputs(self) -> int:
        return self.segments

    @property
    def angles(self) -> Float[Array, " n"]:
        """phi_j = j 2 pi / N, j = 1..N (Sec. IV)."""
        return jnp.arange(1, self.segments + 1) * (2.0 * jnp.pi / self.segments)

    def displacements(self, xi, interaction_length):
        """Segment displacements s_j [m], variance sigma_s^2 / dphi.

        See `docs/model.md#discrete-separation-line`.
        """
        dphi = 2.0 * math.pi / self.segments
        return interaction_length / math.sqrt(dphi) * xi

    def force(self, xi, radius, jump, interaction_length):
        dphi = 2.0 * math.pi / self.segments
        s = self.displacements(xi, interaction_length)
        phi = self.angles
        return radius * jump * dphi * kernels.components(s @ jnp.cos(phi), s @ jnp.sin(phi))


class Off(AbstractSpatialModel):
    """No side load (F_sy = F_sz = 0): a pure parameter-dispersion run (`--side-load off`).
    It draws no random numbers."""

    @property
    def inputs(self) -> int:
        return 0

    def force(self, xi, radius, jump, interaction_length):
        del xi, radius, jump, interaction_length
        return jnp.zeros(2)


SPATIAL_MODELS: dict[str, type[AbstractSpatialModel]] = {
    "direct": Direct,
    "line": Line,
    "off": Off,
}
"""The spatial models by name (the command line's `--spatial` choices)."""


def draw_loads(
    params,
    spatial,
    key: PRNGKeyArray,
    count: int,
    ambient_pressure: Float[ArrayLike, ""],
) -> Float[Array, "count 2"]:
    """`count` independent side loads (F_sy, F_sz) [N] at one ambient pressure, for
    statistical checks of a spatial model (draw k uses `fold_in(key, k)`)."""
    closure = SideLoadClosure.build(params)
    radius, jump = closure.radius_and_pressure_jump(ambient_pressure)
    active = closure.active(ambient_pressure)

    def one(k):
        xi = kernels.normal(kernels.fold_in(key, k), spatial.inputs)
        force = spatial.force(xi, radius, jump, closure.interaction_length)
        return jnp.where(active, force, 0.0)

    return jax.vmap(one)(jnp.arange(count))
