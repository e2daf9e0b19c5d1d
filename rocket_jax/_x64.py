"""Float64 for the whole package: importing `rocket_jax` imports this module first, which
enables `jax_enable_x64` before any other module creates an array (the reference results
and the tests are float64; `--precision float32` casts a run's inputs instead)."""

import jax

jax.config.update("jax_enable_x64", True)
