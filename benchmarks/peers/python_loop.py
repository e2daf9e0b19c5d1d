"""Peer (b): one realization at a time, a plain Python RK4 loop over NumPy arrays (12,).

What a user without JAX writes first. Each realization's normals are drawn up front
(`rng.standard_normal((n_steps, 2))`), the cheapest way to feed such a loop.
"""

from __future__ import annotations

import numpy as np

from .model import rk4_step, side_load_scale


def fly(c, dt: float, n_steps: int, normals=None, force=(0.0, 0.0)) -> np.ndarray:
    """One flight; `normals` (n_steps, 2) draws the random side load, else `force`."""
    y = np.zeros(12)
    buffers = [np.empty(12) for _ in range(5)]
    fy, fz = force
    for step in range(n_steps):
        if normals is not None:
            scale = float(side_load_scale(y[0], c))
            fy, fz = scale * normals[step, 0], scale * normals[step, 1]
        rk4_step(step * dt, y, dt, fy, fz, c, *buffers)
    return y


def run(c, n: int, dt: float, n_steps: int, seed: int = 0, force=None) -> np.ndarray:
    """Final states (12, n) of `n` realizations flown one after the other."""
    rng = np.random.default_rng(seed)
    finals = []
    for _ in range(n):
        if force is None:
            finals.append(fly(c, dt, n_steps, normals=rng.standard_normal((n_steps, 2))))
        else:
            finals.append(fly(c, dt, n_steps, force=force))
    return np.stack(finals, axis=1)
