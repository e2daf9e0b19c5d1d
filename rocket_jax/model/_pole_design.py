"""Controller gains placed from the pitch poles at lift-off (`docs/control.md`).

A `[control]` table may give a natural frequency and a damping ratio instead of the two
gains. The gains then depend on the vehicle (mu_c = T l_g / I), so they are computed
here, where the parameters are built, and not by the file reader (`io`), which only
parses the two numbers into a `PoleDesign`.
"""

from __future__ import annotations

import dataclasses

import equinox as eqx

from ..core._errors import ParameterError
from ._control import design_gains
from ._dynamics import mass_properties, thrust_while_burning
from ._separation import engine_state


def control_authority(params, t: float, altitude: float) -> float:
    """mu_c = T l_g / I [s^-2] at time `t` [s] and `altitude` [m] (0 after burn-out)."""
    nozzle_exit = engine_state(params)
    mp = mass_properties(t, params, nozzle_exit)
    force = float(thrust_while_burning(mp, nozzle_exit, params.atmosphere(altitude)))
    lever = float(params.control.lever(params.vehicle))
    return force * lever / float(mp.pitch_inertia)


class PoleDesign(eqx.Module):
    """The pitch poles a controller's PD gains are placed at, on the pad.

    **Fields:** `natural_frequency` omega_n [rad/s] > 0 and `damping_ratio` zeta [-] > 0.
    """

    natural_frequency: float
    damping_ratio: float

    def __check_init__(self):
        if not (self.natural_frequency > 0.0 and self.damping_ratio > 0.0):
            raise ParameterError(
                "control: natural_frequency and damping_ratio must be > 0", field="control"
            )

    def apply(self, params):
        """`params` with its controller's K_p and K_d from `design_gains` at lift-off
        (mu_c = T(0) l_g / I(0), `control_authority`; the aerodynamic stiffness is 0 on
        the pad). `params.control` holds every other field."""
        mu = control_authority(params, 0.0, 0.0)
        kp, kd = design_gains(mu, self.natural_frequency, self.damping_ratio)
        control = dataclasses.replace(params.control, proportional_gain=kp, derivative_gain=kd)
        return dataclasses.replace(params, control=control)
