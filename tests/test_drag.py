import jax
import jax.numpy as jnp
import numpy as np
import pytest

import rocket_jax as rj
from rocket_jax.model._drag import drag_force

V2_KNOTS = [(0.0, 0.15), (0.8, 0.15), (1.2, 0.40), (1.8, 0.25), (5.0, 0.15)]


def test_default_table_is_suttons_v2_curve():
    table = rj.DragTable()
    for mach, cd in V2_KNOTS:
        assert float(table(mach)) == pytest.approx(cd, abs=1e-15)
    assert float(table(1.0)) == pytest.approx(0.275)  # halfway up the transonic rise
    assert float(table(12.0)) == pytest.approx(0.15)  # held beyond M = 5


@pytest.mark.slow
def test_interpolation_matches_numpy_and_is_differentiable():
    table = rj.DragTable()
    mach = np.linspace(0.0, 8.0, 997)
    np.testing.assert_allclose(table(mach), np.interp(mach, *zip(*V2_KNOTS, strict=True)))
    slope = jax.vmap(jax.grad(table))(jnp.asarray([0.5, 1.0, 1.5, 3.0, 6.0]))
    np.testing.assert_allclose(slope, [0.0, 0.25 / 0.4, -0.15 / 0.6, -0.1 / 3.2, 0.0])


def test_user_table_replaces_the_default():
    table = rj.DragTable(mach=[0.0, 2.0], cd=[0.2, 0.6])
    assert float(table(1.0)) == pytest.approx(0.4)
    assert float(drag_force(0.4, 1.2, 100.0**2, 0.1)) == pytest.approx(0.5 * 0.4 * 1.2 * 1e4 * 0.1)
