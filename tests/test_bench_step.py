"""The jaxpr operation count of `benchmarks/bench_step.py` against hand counts of small
programs: elementwise ops by their output size, transcendentals apart, integer ops apart,
nested jits expanded, a scan's body times its length, a matrix product as 2 m n k."""

import collections
import sys
from pathlib import Path

import jax
import jax.numpy as jnp

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from bench_step import count_jaxpr  # noqa: E402


def _count(fn, *args):
    return count_jaxpr(jax.make_jaxpr(fn)(*args), collections.Counter())


def test_elementwise_transcendental_and_integer_ops_are_told_apart():
    x = jnp.ones(3)
    counts = _count(lambda v: jnp.sin(v * 2.0 + 1.0), x)
    assert counts["float"] == 6 and counts["transcendental"] == 3 and counts["integer"] == 0
    counts = _count(lambda k: (k ^ 7) + 1, jnp.ones(4, dtype=jnp.uint32))
    assert counts["integer"] == 8 and counts["float"] == 0


def test_nested_programs_scans_and_products():
    inner = jax.jit(lambda v: v * v)
    assert _count(lambda v: inner(v) + 1.0, jnp.ones(5))["float"] == 10

    def loop(v):
        return jax.lax.scan(lambda c, _: (c * 0.5 + 1.0, None), v, None, length=4)[0]

    assert _count(loop, jnp.ones(3))["float"] == 4 * 6
    product = _count(lambda a, b: a @ b, jnp.ones((2, 3)), jnp.ones((3, 4)))
    assert product["float"] == 2 * 2 * 3 * 4
