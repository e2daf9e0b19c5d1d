"""What `rocket-jax simulate` reports of one flight, computed once for its summary and
its plot."""

from __future__ import annotations

import dataclasses

import numpy as np

from ..integrate._flight import Trajectory
from ..model._air_load import AIR_VARIABLES
from ..model._control import GIMBAL_VARIABLES
from ..model._gasdynamics import thrust
from ..model._separation import engine_state, exit_altitude
from ..model._state import output_columns, output_variables
from ._stats import crossing_time


@dataclasses.dataclass(frozen=True)
class FlightDigest:
    """Profiles and figures of one flight (NumPy arrays over the saved times, floats).

    **Fields:** `t` [s], `altitude` [m], `speed` |v| [m/s], `mach` [-];
    `side_load_end_altitude` [m], where the mean separation line leaves the nozzle, and
    `side_load_end_time` [s], when the flight crosses it (`None` if it does not);
    `mass_flow` [kg/s] and `thrust_sea_level` [N] of the nozzle; `air`: with the
    aerodynamics on, `air_data_along` (else `None`); `gimbal`: with the control on, the
    `model._control.GIMBAL_VARIABLES` at every saved time (else `None`).
    """

    t: np.ndarray
    altitude: np.ndarray
    speed: np.ndarray
    mach: np.ndarray
    side_load_end_altitude: float
    side_load_end_time: float | None
    mass_flow: float
    thrust_sea_level: float
    air: dict[str, np.ndarray] | None = None
    gimbal: dict[str, np.ndarray] | None = None

    def extra_columns(self) -> dict[str, np.ndarray] | None:
        """The columns `rocket-jax simulate` adds to `trajectory.csv` (`None`: none)."""
        extra = {**(self.air or {}), **(self.gimbal or {})}
        return extra or None


def flight_digest(trajectory: Trajectory, params) -> FlightDigest:
    """The `FlightDigest` of `trajectory`, flown with `params`.

    **Arguments:** `trajectory` (a `Trajectory`), `params` (its `RocketParams`).

    **Returns:** a `FlightDigest`.
    """
    t = np.asarray(trajectory.t)
    altitude = np.asarray(trajectory.state.position[:, 0])
    speed = np.linalg.norm(np.asarray(trajectory.state.velocity), axis=1)
    end_altitude = float(exit_altitude(params))
    nozzle_exit = engine_state(params)
    return FlightDigest(
        t=t,
        altitude=altitude,
        speed=speed,
        mach=speed / np.asarray(params.atmosphere(altitude).speed_of_sound),
        side_load_end_altitude=end_altitude,
        side_load_end_time=crossing_time(t, altitude, end_altitude),
        mass_flow=float(nozzle_exit.mass_flow),
        thrust_sea_level=float(thrust(nozzle_exit, params.atmosphere.pressure(0.0))),
        air=None if params.aero is None else air_data_along(trajectory, params),
        gimbal=None if params.control is None else _columns(trajectory, params, GIMBAL_VARIABLES),
    )


def _columns(trajectory: Trajectory, params, names) -> dict[str, np.ndarray]:
    columns = np.asarray(output_columns(trajectory.state, params))
    variables = output_variables(params)
    return {name: columns[:, variables.index(name)] for name in names}


def air_data_along(trajectory: Trajectory, params) -> dict[str, np.ndarray]:
    """Total angle of attack [rad] and dynamic pressure [Pa] at every saved time
    (`model._air_load.air_data`: the air-relative velocity of the centre of mass, wind
    included), under the names `AIR_VARIABLES`: the columns `rocket-jax simulate` adds to
    `trajectory.csv`."""
    return _columns(trajectory, params, AIR_VARIABLES)
