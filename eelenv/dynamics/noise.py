"""Counter-based random numbers: one independent, reproducible stream per copy.

A batched environment with per-copy seeds cannot afford one NumPy ``Generator``
per copy (a Python loop per step). Instead every random number is a pure
function of (key, episode, domain, index), computed for all copies in one array
operation with the SplitMix64 finaliser (Steele, Lea & Flood 2014), a bijective
mixer of 64-bit integers. A copy seeded with s draws exactly what a single
environment seeded with s draws, whatever the batch size, and regenerating a
stream never depends on what other copies did.

Normals come from pairs of uniforms by the Box–Muller transform, with as few
array passes and temporaries as possible: a batched env draws them every step.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["key_from_seed", "mix64", "normal_at", "normals", "normals_from_seed", "stream_seed"]

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_EPISODE = np.uint64(0xD6E8FEB86659FD93)
_DOMAIN = np.uint64(0xA0761D6478BD642F)
_S30, _S27, _S31, _S32 = (np.uint64(k) for k in (30, 27, 31, 32))
_LOW = np.uint64(0xFFFFFFFF)
_ANGLE = np.float32(2.0 * np.pi * 2.0**-32)


def mix64(z: NDArray[np.uint64]) -> NDArray[np.uint64]:
    """SplitMix64 finaliser, element-wise (uint64 arithmetic wraps modulo 2⁶⁴)."""
    z = np.array(z, dtype=np.uint64)  # a copy: mixed in place below
    _mix_inplace(z, np.empty_like(z))
    return z


def key_from_seed(seed: int | NDArray[np.integer]) -> NDArray[np.uint64]:
    """64-bit stream keys from non-negative integer seeds (array like ``seed``)."""
    s = np.asarray(seed, dtype=np.uint64)
    return mix64(np.atleast_1d(s) * _GOLDEN + _GOLDEN)


def _mix_inplace(z: NDArray[np.uint64], tmp: NDArray[np.uint64]) -> None:
    """:func:`mix64` in place (``tmp`` is scratch of the same shape): no temporaries."""
    np.right_shift(z, _S30, out=tmp)
    z ^= tmp
    z *= _M1
    np.right_shift(z, _S27, out=tmp)
    z ^= tmp
    z *= _M2
    np.right_shift(z, _S31, out=tmp)
    z ^= tmp


_STEPS: dict[int, NDArray[np.uint64]] = {}


def _golden_steps(pairs: int) -> NDArray[np.uint64]:
    """0, γ, 2γ, … (pairs entries), cached: the SplitMix64 counter increments."""
    s = _STEPS.get(pairs)
    if s is None:
        s = _STEPS[pairs] = np.arange(pairs, dtype=np.uint64) * _GOLDEN
    return s


def stream_seed(key: NDArray[np.uint64], episode: NDArray[np.uint64],
                domain: int) -> NDArray[np.uint64]:
    """The SplitMix64 seed of the streams (key, episode, domain): fixed for an
    episode, so a batched env computes it once per episode (see :func:`normal_at`)."""
    z = np.asarray(episode, dtype=np.uint64) * _EPISODE
    z += np.uint64((int(domain) * int(_DOMAIN)) % 2**64)  # (wraps: no scalar overflow)
    z += np.asarray(key, dtype=np.uint64)
    _mix_inplace(z, np.empty_like(z))
    return z


def _box_muller(z: NDArray[np.uint64]) -> tuple[NDArray[np.float64], NDArray[np.float32]]:
    """(r, angle) of the pair counters ``z`` (consumed in place): r = √(−2 ln u₁)
    from the mixed high half, the angle 2πu₂ (single precision) from the low half."""
    tmp = np.empty_like(z)
    _mix_inplace(z, tmp)
    np.right_shift(z, _S32, out=tmp)
    r = tmp.astype(np.float64)
    r += 0.5
    r *= 2.0**-32
    np.log(r, out=r)
    r *= -2.0
    np.sqrt(r, out=r)
    z &= _LOW
    angle = z.astype(np.float32)
    angle *= _ANGLE
    return r, angle


def normals(key: NDArray[np.uint64], episode: NDArray[np.uint64], domain: int,
            start: NDArray[np.int64] | int, count: int) -> NDArray[np.float64]:
    """Standard normals, shape (len(key), count): entries start … start + count − 1
    of the stream (key, episode, domain) of each copy.

    The stream is SplitMix64 seeded with mix(key + episode·η + domain·δ) (η, δ odd
    constants; the keys are mixed already, :func:`key_from_seed`): pair p
    is mix(seed + (p + 1)·γ), whose two 32-bit halves give entries 2p and 2p + 1
    by Box–Muller: r = √(−2 ln u₁) from the high half (resolution 2⁻³², so
    |z| ≤ 6.7) and the angle 2πu₂ from the low half, whose cosine and sine are
    taken in single precision (the float64 ones cost 7× more; the normals are
    then accurate to about 1e-7 relative, far below what a noise source needs).
    The numbers depend only on (key, episode, domain, index), never on the
    batch or on how a stream is split into calls (:func:`normal_at` draws one).
    """
    return normals_from_seed(stream_seed(key, episode, domain), start, count)


def normals_from_seed(seed: NDArray[np.uint64], start: NDArray[np.int64] | int,
                      count: int) -> NDArray[np.float64]:
    """:func:`normals` of the streams with seeds ``seed`` (:func:`stream_seed`)."""
    N = seed.shape[0]
    pairs = (count + 2) // 2
    if np.ndim(start) == 0:
        offset = int(start) & 1
        pairs = (offset + count + 1) // 2
        z = seed[:, None] + ((int(start) >> 1) + 1 + np.arange(pairs, dtype=np.uint64)) * _GOLDEN
    else:
        start = np.asarray(start, dtype=np.int64)
        offset = start & 1
        z = (seed + ((start >> 1).astype(np.uint64) + np.uint64(1)) * _GOLDEN)[:, None]
        z = z + _golden_steps(pairs)
    r, angle = _box_muller(z)
    out = np.empty((N, 2 * pairs))
    np.multiply(r, np.cos(angle), out=out[:, 0::2])
    np.multiply(r, np.sin(angle), out=out[:, 1::2])
    if np.ndim(offset) == 0:
        return out[:, offset:offset + count]
    if not offset.any():
        return out[:, :count]
    cols = offset[:, None] + np.arange(count)[None, :]
    return np.take_along_axis(out, cols, axis=1)


def normal_at(seed: NDArray[np.uint64], index: NDArray[np.int64]) -> NDArray[np.float64]:
    """Entry ``index[i]`` of the stream with seed ``seed[i]`` (:func:`stream_seed`) for
    every copy i, equal bit for bit to the same entry from :func:`normals`: one
    normal a copy for a batch whose copies are at different points of their streams."""
    index = np.asarray(index, dtype=np.int64)
    z = (index >> 1).astype(np.uint64)
    z += np.uint64(1)
    z *= _GOLDEN
    z += seed
    r, angle = _box_muller(z)
    return np.where(index & 1, r * np.sin(angle), r * np.cos(angle))
