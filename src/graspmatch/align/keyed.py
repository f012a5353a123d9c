"""Keyed random numbers: a uniform number per *item* (a point, a pair, a triangle), not per position.

The fast search draws its random subsets (the vertex grid's order, the hubs, the thinning of the
distance shells, the order in which matches are pruned) from these.  A positional draw
(``rng.random(len(items))``) gives item k the k-th number of the stream, so one item more or less
near the start (a point that moves across a voxel boundary, a pair that enters a float32 distance
band by the last bit on another CPU or BLAS build) shifts every later item onto another number and
changes the whole subset: the counts of valid alignments then change as much as with a new seed.
Here each item's number is a hash of the seed, a stream id and the item's indices (SplitMix64,
Steele et al. 2014), so an item that flips changes its own membership only.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)


def _mix(z: NDArray[np.uint64]) -> NDArray[np.uint64]:
    """SplitMix64's finaliser (a bijection of uint64 with good avalanche)."""
    z = z + _GOLDEN
    z = (z ^ (z >> np.uint64(30))) * _M1
    z = (z ^ (z >> np.uint64(27))) * _M2
    return z ^ (z >> np.uint64(31))


def keyed_uniform(seed: int, stream: int, *keys: NDArray[np.integer]) -> NDArray[np.float64]:
    """Uniform numbers in [0, 1), one per element of the (broadcast) integer ``keys``, that depend
    only on ``seed``, ``stream`` and the keys' values (not on their positions)."""
    with np.errstate(over="ignore"):
        h = _mix(np.array([(int(seed) & 0xFFFFFFFFFFFFFFFF)], dtype=np.uint64))
        h = _mix(h ^ np.uint64(int(stream) & 0xFFFFFFFFFFFFFFFF))
        for k in keys:
            h = _mix(h ^ np.asarray(k).astype(np.uint64))
    return (h >> np.uint64(11)).astype(np.float64) * (1.0 / 2.0**53)


def keyed_order(seed: int, stream: int, *keys: NDArray[np.integer]) -> NDArray[np.int64]:
    """A permutation sorting items by their keyed numbers (ties, of probability 2^-53, by position)."""
    return np.argsort(keyed_uniform(seed, stream, *keys), kind="stable")
