"""Shared fixtures. Importing rocket_jax enables float64; every test runs in float64.

The tests run on two XLA CPU devices (this machine's two cores), so that the ensemble
engine spreads its blocks over both; set before JAX is first imported.
"""

import os

os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=2")

import jax  # noqa: E402
import pytest  # noqa: E402

import rocket_jax as rj  # noqa: E402

assert jax.config.jax_enable_x64, "rocket_jax must enable float64"


@pytest.fixture(scope="session")
def paper():
    return rj.presets.paper()


@pytest.fixture(scope="session")
def literal():
    return rj.presets.literal()
