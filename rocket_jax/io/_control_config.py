"""The `[control]` table of a parameter file (`model._control`, `docs/control.md`).

```toml
[control]                     # gains directly ...
proportional_gain = 1.44      # K_p [-]
derivative_gain = 0.336       # K_d [s]
# or from the pitch poles at lift-off, instead of the two gains:
# natural_frequency = 6.0     # omega_n [rad/s]
# damping_ratio = 0.7         # zeta [-]
actuator_time_constant = 0.05 # tau [s], 0: ideal
max_angle_deg = 5.0
max_rate_deg_s = 30.0
# pivot_from_apex = 10.0      # [m]; default the nozzle exit
# limits = "smooth"           # default "hard"
```
"""

from __future__ import annotations

import dataclasses

from ..analysis._control import control_authority
from ..model._control import GimbalControl, design_gains
from ._aero_config import _build, _fail, _known, _number, _table, toml_line

DESIGN_KEYS = ("natural_frequency", "damping_ratio")
GAIN_KEYS = ("proportional_gain", "derivative_gain")


def control_from_table(values, params, source: str = "config") -> GimbalControl:
    """The `GimbalControl` of a `[control]` table for the vehicle `params`: with
    `natural_frequency` and `damping_ratio`, the gains of `design_gains` at lift-off
    (mu_c = T(0) l_g / I(0); the aerodynamic stiffness is 0 on the pad)."""
    values = _table("control", values, source)
    _known("control", GimbalControl, values, source, extra=DESIGN_KEYS)
    design = {k: values.pop(k) for k in DESIGN_KEYS if k in values}
    if design:
        if len(design) != 2 or any(k in values for k in GAIN_KEYS):
            _fail(
                source,
                "control: give natural_frequency and damping_ratio together, instead of "
                "proportional_gain and derivative_gain",
                "control",
            )
        frequency = _number("control.natural_frequency", design["natural_frequency"], source)
        ratio = _number("control.damping_ratio", design["damping_ratio"], source)
        if frequency <= 0.0 or ratio <= 0.0:
            _fail(source, "control: natural_frequency and damping_ratio must be > 0", "control")
        draft = _build(GimbalControl, "control", values, source)
        mu = control_authority(dataclasses.replace(params, control=draft), 0.0, 0.0)
        values |= dict(zip(GAIN_KEYS, design_gains(mu, frequency, ratio), strict=True))
    return _build(GimbalControl, "control", values, source)


def control_dump_lines(params) -> list[str]:
    """The `[control]` table of `params` (none when it is `None`): the gains, not the
    design they may have come from."""
    if params.control is None:
        return []
    lines = ["", "[control]"]
    for field in dataclasses.fields(params.control):
        lines.append(toml_line(field.name, getattr(params.control, field.name)))
    return lines
