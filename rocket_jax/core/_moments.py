"""Centred moments of a sample, merged part by part, and their standard errors.

A `Moments` holds a count, a mean and the sums M_k of k-th powers of deviations from the
mean (M2 always; M3 and M4 where asked for). The mean and M2 may be PyTrees (a gradient
shaped like the parameters); M3 and M4 are arrays. Parts merge with the pairwise formulas
of Chan et al. (mean, M2) and of Pebay, 2008 (M3, M4), which do not cancel as sums of
powers do; merged in a fixed order, the result does not depend on how the sample was
cut. `CoMoments` adds the co-moment sum of two samples of the same realizations.

`Moments.of_block` runs inside a compiled program (JAX, with a validity mask), its sums
over the block in the fixed order of `core._summation.pairwise_sum`, so that a block's
moments do not depend on the cores, threads or devices of the process that computes them;
`Moments.of_samples`, `merge` and the standard errors run on the host (NumPy).
"""

from __future__ import annotations

import math
from typing import Any

import equinox as eqx
import jax.numpy as jnp
import jax.tree_util as jtu
import numpy as np

from ._summation import pairwise_sum


def _centred(x, valid, safe_count):
    """Mean over axis 0 of the rows of `x` where `valid`, and the deviations from it (0
    in the rows not valid)."""
    weights = valid.reshape(valid.shape + (1,) * (x.ndim - 1))
    mean = pairwise_sum(jnp.where(weights, x, 0.0)) / safe_count
    return mean, jnp.where(weights, x - mean, 0.0)


def _split(pairs):
    """Two trees from a tree of pairs."""
    is_pair = lambda x: isinstance(x, tuple)  # noqa: E731
    first = jtu.tree_map(lambda pair: pair[0], pairs, is_leaf=is_pair)
    return first, jtu.tree_map(lambda pair: pair[1], pairs, is_leaf=is_pair)


class Moments(eqx.Module):
    """Count, mean and sums of powers of deviations of a sample (module docstring).

    **Fields:** `count` (a number); `mean` and `m2` (arrays over the sample's other axes,
    or PyTrees of them); `m3`, `m4` (arrays, or `None` where not computed).
    """

    count: Any
    mean: Any
    m2: Any
    m3: Any = None
    m4: Any = None

    @classmethod
    def of_block(cls, x, valid, *, higher: bool = False) -> Moments:
        """The moments over axis 0 of the rows of `x` (an array or a PyTree of them)
        where `valid` (bool, one per row), in JAX; `higher`: also M3 and M4."""
        moments, _ = cls.centred_block(x, valid, higher=higher)
        return moments

    @classmethod
    def centred_block(cls, x, valid, *, higher: bool = False) -> tuple[Moments, Any]:
        """`of_block`, and the deviations of the valid rows from the mean (0 elsewhere)."""
        count = jnp.sum(valid)
        safe_count = jnp.maximum(count, 1)
        mean, deviation = _split(jtu.tree_map(lambda a: _centred(a, valid, safe_count), x))
        m2 = jtu.tree_map(lambda d: pairwise_sum(d**2), deviation)
        if not higher:
            return cls(count, mean, m2), deviation
        m3 = pairwise_sum(deviation**3)
        m4 = pairwise_sum(deviation**4)
        return cls(count, mean, m2, m3, m4), deviation

    @classmethod
    def of_samples(cls, samples: np.ndarray, axis: int = 0, *, higher: bool = True) -> Moments:
        """The moments of NumPy `samples` along `axis` (all of them valid)."""
        count = samples.shape[axis]
        deviations = samples - samples.mean(axis=axis, keepdims=True)
        m2 = np.sum(deviations**2, axis=axis)
        mean = np.squeeze(samples.mean(axis=axis, keepdims=True), axis=axis)
        if not higher:
            return cls(count, mean, m2)
        return cls(
            count, mean, m2, np.sum(deviations**3, axis=axis), np.sum(deviations**4, axis=axis)
        )

    def merge(self, other: Moments) -> Moments:
        """The moments of both samples (NumPy, on the host); an empty part drops out."""
        if self.count == 0:
            return other
        if other.count == 0:
            return self
        na, nb = int(self.count), int(other.count)
        n = na + nb
        weight = na * nb / n
        delta = jtu.tree_map(lambda a, b: b - a, self.mean, other.mean)
        mean = jtu.tree_map(lambda a, d: a + d * (nb / n), self.mean, delta)
        m2 = jtu.tree_map(lambda a, b, d: a + b + d**2 * weight, self.m2, other.m2, delta)
        if self.m3 is None:
            return Moments(n, mean, m2)
        m3 = (
            self.m3
            + other.m3
            + delta**3 * (na * nb * (na - nb) / n**2)
            + 3.0 * delta * (na * other.m2 - nb * self.m2) / n
        )
        m4 = (
            self.m4
            + other.m4
            + delta**4 * (na * nb * (na * na - na * nb + nb * nb) / n**3)
            + 6.0 * delta**2 * (na * na * other.m2 + nb * nb * self.m2) / n**2
            + 4.0 * delta * (na * other.m3 - nb * self.m3) / n
        )
        return Moments(n, mean, m2, m3, m4)

    @property
    def variance(self):
        """The sample variance s^2 = M2 / (count - 1)."""
        return self.m2 / (self.count - 1)

    @property
    def std(self):
        """The sample standard deviation s (ddof = 1)."""
        return np.sqrt(self.m2 / (self.count - 1))

    @property
    def mean_stderr(self):
        """The standard error of the mean, s / sqrt(count)."""
        return np.sqrt(self.m2 / (self.count - 1) / self.count)

    @property
    def variance_stderr(self) -> np.ndarray:
        """The standard error of s^2 from M4: sqrt(Var(s^2)), with
        Var(s^2) = (mu_4 - s^4 (n - 3) / (n - 1)) / n and mu_4 = M4 / n (the sampling
        variance of s^2 for independent draws; for normal ones 2 sigma^4 / (n - 1));
        NaN for n < 4."""
        count = self.count
        if count < 4:
            return np.full(np.shape(self.m2), np.nan)
        variance = self.m2 / (count - 1)
        var_of_variance = (self.m4 / count - variance**2 * (count - 3) / (count - 1)) / count
        return np.sqrt(np.maximum(var_of_variance, 0.0))

    @property
    def std_stderr(self) -> np.ndarray:
        """The standard error of s: se(s^2) / (2 s) (`variance_stderr`); 0 where s = 0,
        NaN for n < 4."""
        if self.count < 4:
            return np.full(np.shape(self.m2), np.nan)
        std = np.sqrt(self.m2 / (self.count - 1))
        positive = std > 0
        return np.where(positive, self.variance_stderr / (2.0 * np.where(positive, std, 1.0)), 0.0)


class CoMoments(eqx.Module):
    """The moments of two samples x and y of the same realizations and their co-moment
    sum sum((x - mean x)(y - mean y)).

    **Fields:** `x`, `y` (`Moments`; y's mean and M2 may be PyTrees) and `xy`, shaped like
    y's mean (x is broadcast against each leaf of y from the left).
    """

    x: Moments
    y: Moments
    xy: Any

    @classmethod
    def of_block(cls, x, y, valid) -> CoMoments:
        """The co-moments over axis 0 of the rows where `valid`, in JAX."""
        x_moments, x_dev = Moments.centred_block(x, valid)
        y_moments, y_dev = Moments.centred_block(y, valid)

        def co_moment(dev):
            paired = x_dev.reshape(x_dev.shape + (1,) * (dev.ndim - x_dev.ndim))
            return pairwise_sum(paired * dev)

        return cls(x_moments, y_moments, jtu.tree_map(co_moment, y_dev))

    def merge(self, other: CoMoments) -> CoMoments:
        """The co-moments of both samples (NumPy, on the host)."""
        if self.x.count == 0:
            return other
        if other.x.count == 0:
            return self
        na, nb = int(self.x.count), int(other.x.count)
        weight = na * nb / (na + nb)
        delta_x = other.x.mean - self.x.mean

        def co_moment(a, b, ma, mb):
            delta = mb - ma
            paired = np.reshape(
                delta_x, np.shape(delta_x) + (1,) * (np.ndim(delta) - np.ndim(delta_x))
            )
            return a + b + paired * delta * weight

        xy = jtu.tree_map(co_moment, self.xy, other.xy, self.y.mean, other.y.mean)
        return CoMoments(self.x.merge(other.x), self.y.merge(other.y), xy)

    @property
    def mean_covariance(self):
        """Cov(mean x, mean y) = xy / (n - 1) / n; NaN for n < 2."""
        n = self.x.count
        if n < 2:
            return jtu.tree_map(lambda c: np.full(np.shape(c), np.nan), self.xy)
        return jtu.tree_map(lambda c: c / (n - 1) / n, self.xy)


def stderr_of_mean(samples: np.ndarray) -> np.ndarray:
    """s / sqrt(n) of each column of NumPy `samples` (n, ...), from their `Moments`
    (s with ddof = 1; NaN for n < 2). The same numbers as
    `np.std(samples, axis=0, ddof=1) / sqrt(n)`, to the last bit."""
    n = samples.shape[0]
    if n < 2:
        return np.full(samples.shape[1:], np.nan)
    return Moments.of_samples(samples, higher=False).std / math.sqrt(n)
