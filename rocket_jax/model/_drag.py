"""Aerodynamic drag: the drag law of Eq. 4 and a Mach-dependent drag coefficient (Fig. 2).

The paper shows C_D(M) only as a figure (its Ref. 30). The default table is Sutton's V-2
curve (`docs/model.md#unstated-inputs`): C_D = 0.15 up to M = 0.8, rising linearly to 0.40
at M = 1.2, then 0.25 at M = 1.8 and 0.15 at M = 5 and beyond. Between the knots C_D is
interpolated linearly and held constant outside, as a sum of clipped ramps
(`kernels.piecewise_linear`: no search in the hot loop).
"""

from __future__ import annotations

import equinox as eqx
import jax
import numpy as np
from jaxtyping import ArrayLike, Float

from ..core._errors import ParameterError, as_float, check_range
from ._kernels import piecewise_linear


class DragTable(eqx.Module):
    """Piecewise-linear drag coefficient C_D(M).

    **Fields:**

    - `mach`: strictly increasing Mach numbers of the knots [-].
    - `cd`: drag coefficients at the knots [-], non-negative.
    - `scale`: a factor on the whole curve [-], >= 0 (default 1): C_D(M) = scale x the
      interpolated table, so that one number disperses or calibrates the drag.

    Pass your own arrays to replace the default V-2 curve, e.g.
    `DragTable(mach=[0.0, 10.0], cd=[0.3, 0.3])` for a constant C_D.
    """

    mach: Float[jax.Array, " knots"] = eqx.field(
        default=(0.0, 0.8, 1.2, 1.8, 5.0), converter=as_float
    )
    cd: Float[jax.Array, " knots"] = eqx.field(
        default=(0.15, 0.15, 0.40, 0.25, 0.15), converter=as_float
    )
    scale: jax.Array = eqx.field(default=1.0, converter=as_float)

    def __check_init__(self):
        check_range("drag.scale", self.scale, ge=0.0)
        if isinstance(self.mach, jax.core.Tracer) or isinstance(self.cd, jax.core.Tracer):
            return
        mach, cd = np.asarray(self.mach), np.asarray(self.cd)
        if mach.ndim != 1 or mach.shape != cd.shape or mach.size < 2:
            raise ParameterError(
                f"drag.mach and drag.cd must be 1-D of equal length >= 2, got shapes "
                f"{mach.shape} and {cd.shape}"
            )
        check_range("drag.mach", mach, ge=0.0)
        check_range("drag.cd", cd, ge=0.0)
        if not np.all(np.diff(mach) > 0):
            raise ParameterError(f"drag.mach = {mach.tolist()} must be strictly increasing")

    def __call__(self, mach: Float[ArrayLike, "*m"]) -> Float[jax.Array, "*m"]:
        """C_D at Mach number `mach`."""
        return self.scale * piecewise_linear(mach, self.mach, self.cd)


def drag_force(
    cd: Float[ArrayLike, ""],
    density: Float[ArrayLike, ""],
    speed_squared: Float[ArrayLike, ""],
    reference_area: Float[ArrayLike, ""],
) -> Float[jax.Array, ""]:
    """Magnitude of the drag of Eq. 4, 0.5 C_D rho |v|^2 A_R [N], acting along -i."""
    return 0.5 * cd * density * speed_squared * reference_area
