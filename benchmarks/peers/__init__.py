"""Peers of rocket_jax's ensemble for `benchmarks/bench_ensemble.py` (see its README).

`model` holds the one NumPy right-hand side; `numpy_vectorized`, `python_loop` and
`numba_parallel` run it three ways; `rocketpy_flight` flies a comparable deterministic
rocket with RocketPy. Each runner's `run(c, n, dt, n_steps, seed, force)` returns the
final states, shape (12, n); `force=None` samples the paper's per-step random side load
(`Direct` x `PerStep`, NumPy's own random numbers), a pair (F_sy, F_sz) [N] holds that
constant force instead (the deterministic flights the tests compare with rocket_jax).
"""
