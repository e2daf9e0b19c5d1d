"""Shared fixtures. Importing rocket_jax enables float64; every test runs in float64."""

import jax
import pytest

import rocket_jax as rj

assert jax.config.jax_enable_x64, "rocket_jax must enable float64"


@pytest.fixture(scope="session")
def paper():
    return rj.presets.paper()


@pytest.fixture(scope="session")
def literal():
    return rj.presets.literal()
