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
# limit_shape = "conical"     # default "square": each axis
# rate_hz = 50.0              # a sampled controller [Hz]; default continuous
# delay_s = 0.01              # its delay [s], at most 1 / rate_hz; default 0
# attitude_noise_deg = 0.05   # sensor noise per sample (sampled only); default none
# rate_noise_deg_s = 0.5
# rate_filter_hz = 10.0       # a first-order filter on the measured rate; default none
```
"""

from __future__ import annotations

from ..core._errors import ParameterError
from ..model._control import GimbalControl
from ..model._pole_design import PoleDesign
from ._toml import as_table, build, check_known, fail, module_lines, number

DESIGN_KEYS = ("natural_frequency", "damping_ratio")
GAIN_KEYS = ("proportional_gain", "derivative_gain")


CONTROL_OPTIONS = (
    "limit_shape",
    "rate_hz",
    "delay_s",
    "attitude_noise_deg",
    "rate_noise_deg_s",
    "rate_filter_hz",
)
"""`[control]` keys added after the table's first version: left out of dumps while they
hold their defaults, so that a table is written as before them."""


def control_from_table(values, source: str = "config") -> tuple[GimbalControl, PoleDesign | None]:
    """The `GimbalControl` of a `[control]` table and, when the table gives
    `natural_frequency` and `damping_ratio` instead of the two gains, the `PoleDesign`
    its gains are to be placed from (`PoleDesign.apply`, once the vehicle is known; the
    controller returned then holds the default gains). Reads only: no physics."""
    values = as_table("control", values, source)
    check_known("control", GimbalControl, values, source, extra=DESIGN_KEYS)
    design = {k: values.pop(k) for k in DESIGN_KEYS if k in values}
    control = build(GimbalControl, "control", values, source)
    if not design:
        return control, None
    if len(design) != 2 or any(k in values for k in GAIN_KEYS):
        fail(
            source,
            "control: give natural_frequency and damping_ratio together, instead of "
            "proportional_gain and derivative_gain",
            "control",
        )
    numbers = {k: number(f"control.{k}", v, source) for k, v in design.items()}
    try:
        return control, PoleDesign(**numbers)
    except ParameterError as error:
        fail(source, str(error), "control")


def control_dump_lines(params) -> list[str]:
    """The `[control]` table of `params` (none when it is `None`): the gains, not the
    design they may have come from."""
    if params.control is None:
        return []
    return module_lines("control", params.control, options=CONTROL_OPTIONS)
