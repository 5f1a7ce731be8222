"""Counter-based random numbers: one independent, reproducible stream per copy.

A batched environment with per-copy seeds cannot afford one NumPy ``Generator``
per copy (a Python loop per step). Instead every random number is a pure
function of (key, episode, domain, index), computed for all copies in one array
operation with the SplitMix64 finaliser (Steele, Lea & Flood 2014), a bijective
mixer of 64-bit integers. A copy seeded with s draws exactly what a single
environment seeded with s draws, whatever the batch size, and regenerating a
stream never depends on what other copies did.

Normals come from pairs of uniforms by the Box–Muller transform.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["key_from_seed", "mix64", "normals"]

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_EPISODE = np.uint64(0xD6E8FEB86659FD93)
_DOMAIN = np.uint64(0xA0761D6478BD642F)
_S30, _S27, _S31, _S32 = (np.uint64(k) for k in (30, 27, 31, 32))
_LOW = np.uint64(0xFFFFFFFF)


def mix64(z: NDArray[np.uint64]) -> NDArray[np.uint64]:
    """SplitMix64 finaliser, element-wise (uint64 arithmetic wraps modulo 2⁶⁴)."""
    z = np.asarray(z, dtype=np.uint64)
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


def key_from_seed(seed: int | NDArray[np.integer]) -> NDArray[np.uint64]:
    """64-bit stream keys from non-negative integer seeds (array like ``seed``)."""
    s = np.asarray(seed, dtype=np.uint64)
    return mix64(np.atleast_1d(s) * _GOLDEN + _GOLDEN)


def normals(key: NDArray[np.uint64], episode: NDArray[np.uint64], domain: int,
            start: NDArray[np.int64] | int, count: int) -> NDArray[np.float64]:
    """Standard normals, shape (len(key), count): entries start … start + count − 1
    of the stream (key, episode, domain) of each copy.

    The stream is SplitMix64 seeded with mix(key ⊕ mix(episode, domain)): pair p
    is mix(seed + (p + 1)·γ), whose two 32-bit halves give entries 2p and 2p + 1
    by Box–Muller (r cos, r sin; resolution 2⁻³², so |z| ≤ 6.7).
    """
    key = np.asarray(key, dtype=np.uint64)
    tag = np.asarray(episode, dtype=np.uint64) * _EPISODE + np.uint64(domain) * _DOMAIN
    seed = mix64(key ^ mix64(tag))
    start = np.broadcast_to(np.asarray(start, dtype=np.int64), key.shape)
    offset = start % 2
    pairs = (count + 2) // 2
    p = (start // 2).astype(np.uint64)[:, None] + np.arange(1, pairs + 1, dtype=np.uint64)
    z = mix64(seed[:, None] + p * _GOLDEN)
    r = np.sqrt(-2.0 * np.log(((z >> _S32).astype(np.float64) + 0.5) * 2.0**-32))
    angle = (z & _LOW).astype(np.float64) * (2.0 * np.pi * 2.0**-32)
    out = np.empty((key.shape[0], 2 * pairs))
    np.multiply(r, np.cos(angle), out=out[:, 0::2])
    np.multiply(r, np.sin(angle), out=out[:, 1::2])
    if not offset.any():
        return out[:, :count]
    cols = offset[:, None] + np.arange(count)[None, :]
    return np.take_along_axis(out, cols, axis=1)
