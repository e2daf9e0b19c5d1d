"""The physical model: parameters and presets, atmosphere, drag, gas dynamics, flow separation,
6-DOF dynamics and the side-load models (`docs/model.md`)."""
