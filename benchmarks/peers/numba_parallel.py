"""Peer (d): the same right-hand side compiled by numba, `@njit(parallel=True)` over
realizations (`prange`), no fastmath: the compiled-CPU reference.

Each realization draws its normals from numba's per-thread generator, seeded once per
call; numba threads: `NUMBA_NUM_THREADS` (default: every core).
"""

from __future__ import annotations

import numba
import numpy as np

from .model import rk4_step, side_load_scale


@numba.njit(parallel=True, cache=True)
def _run(c, n, dt, n_steps, seed, random, fy0, fz0):
    np.random.seed(seed)  # noqa: NPY002 - numba supports only the legacy generator
    finals = np.zeros((12, n))
    for i in numba.prange(n):
        y = np.zeros(12)
        k1, k2, k3, k4, stage = np.empty(12), np.empty(12), np.empty(12), np.empty(12), np.empty(12)
        fy, fz = fy0, fz0
        for step in range(n_steps):
            if random:
                scale = side_load_scale(y[0], c)
                fy = scale * np.random.standard_normal()  # noqa: NPY002
                fz = scale * np.random.standard_normal()  # noqa: NPY002
            rk4_step(step * dt, y, dt, fy, fz, c, k1, k2, k3, k4, stage)
        finals[:, i] = y
    return finals


def run(c, n: int, dt: float, n_steps: int, seed: int = 0, force=None) -> np.ndarray:
    """Final states (12, n); the first call compiles (time it apart)."""
    fy, fz = (0.0, 0.0) if force is None else (float(force[0]), float(force[1]))
    return _run(c, n, float(dt), n_steps, seed, force is None, fy, fz)
