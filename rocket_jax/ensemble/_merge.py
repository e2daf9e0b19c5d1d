"""Host-side merge of per-block statistics, in block order (Chan et al.'s pairwise
formulas), so that merged statistics are bit-identical for any chunking or device count."""

from __future__ import annotations

import numpy as np


def merge_moments(total, block):
    """Chan et al. pairwise merge of (count, mean, M2, min, max); empty parts drop out."""
    if total is None or total[0] == 0:
        return block
    if block[0] == 0:
        return total
    na, ma, m2a, mina, maxa = total
    nb, mb, m2b, minb, maxb = block
    n = na + nb
    delta = mb - ma
    mean = ma + delta * (nb / n)
    m2 = m2a + m2b + delta**2 * (na * nb / n)
    return n, mean, m2, np.minimum(mina, minb), np.maximum(maxa, maxb)
