"""Peer (a): NumPy, vectorised over realizations, one Python loop over time steps."""

from __future__ import annotations

import numpy as np

from .model import rk4_step, side_load_scale


def run(c, n: int, dt: float, n_steps: int, seed: int = 0, force=None) -> np.ndarray:
    """Final states (12, n) of `n` realizations flown for `n_steps` steps of `dt`."""
    rng = np.random.default_rng(seed)
    y = np.zeros((12, n))
    buffers = [np.empty_like(y) for _ in range(5)]
    for step in range(n_steps):
        if force is None:
            scale = side_load_scale(y[0], c)
            fy, fz = scale * rng.standard_normal((2, n))
        else:
            fy, fz = force
        rk4_step(step * dt, y, dt, fy, fz, c, *buffers)
    return y
