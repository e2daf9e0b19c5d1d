"""What a run is made of, as its files report it: where the parameters came from
(`ParameterChoice`) and the side-load options as given (`SideLoadOptions`, which builds
the `SideLoadSpec`). The command line parses its arguments into these once."""

from __future__ import annotations

import dataclasses

import numpy as np

from ..model._params import ParameterError
from ..model._sideload import SideLoadSpec
from ..model._spatial import SPATIAL_MODELS
from ..model._temporal import TEMPORAL_MODELS


@dataclasses.dataclass(frozen=True)
class ParameterChoice:
    """Where a command's parameters come from, resolved in the precedence command line >
    config file > preset: what its summaries report.

    **Fields:** the `preset`, `thrust_model` and `attitude` used and the --set
    `overrides`, in the order given.
    """

    preset: str
    thrust_model: str
    attitude: str
    overrides: tuple[str, ...]


@dataclasses.dataclass(frozen=True)
class SideLoadOptions:
    """The side-load options of a command, as given; `spec` makes the `SideLoadSpec`.

    **Fields:** `side_load` (`"on"`, or `"off"` for none), the models `spatial` (with
    `segments` for line) and `temporal` (with `hold_time` [s] for held,
    `correlation_time` [s] for ou) and the `gate_width`. `hold_time` and
    `correlation_time` must be finite and > 0 whichever model is chosen (raises
    `ParameterError` naming the flag).
    """

    side_load: str
    spatial: str
    segments: int
    temporal: str
    hold_time: float
    correlation_time: float
    gate_width: float = 0.0

    def __post_init__(self):
        for name, value in (
            ("--hold-time", self.hold_time),
            ("--correlation-time", self.correlation_time),
        ):
            if not (np.isfinite(value) and value > 0):
                raise ParameterError(f"{name} = {value} is not allowed: it must be finite and > 0")

    def spec(self) -> SideLoadSpec:
        """The `SideLoadSpec` (models from the registries `SPATIAL_MODELS`,
        `TEMPORAL_MODELS`; a bad gate width raises `ParameterError` with field `gate_width`)."""
        options = {
            "line": {"segments": self.segments},
            "held": {"hold_time": self.hold_time},
            "ou": {"correlation_time": self.correlation_time},
        }
        spatial_name = "off" if self.side_load == "off" else self.spatial
        spatial = SPATIAL_MODELS[spatial_name](**options.get(spatial_name, {}))
        temporal = TEMPORAL_MODELS[self.temporal](**options.get(self.temporal, {}))
        return SideLoadSpec(spatial, temporal, self.gate_width)

    def describe(self) -> str:
        """`"side loads off"` or the models, e.g. `"direct/per_step"`."""
        return "side loads off" if self.side_load == "off" else f"{self.spatial}/{self.temporal}"
