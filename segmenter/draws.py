"""The RANSAC draws: a splitmix64 stream of our own, the same numbers compiled or not.

numpy's Generator does not exist inside numba, and numba's ``np.random`` does not give numpy's
numbers when the JIT is off. This stream is whole-array ``uint64`` arithmetic (which wraps
modulo 2**64 silently in numpy and in numba alike), so the same state gives the same floats
under ``NUMBA_DISABLE_JIT=1`` as compiled.
"""

from __future__ import annotations

import math

import numpy as np

from scanseg.jit import kernel

_GAMMA = np.uint64(0x9E3779B97F4A7C15)  # splitmix64's increment (2**64 / golden ratio)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30 = np.uint64(30)
_S27 = np.uint64(27)
_S31 = np.uint64(31)
_S11 = np.uint64(11)
_ULP = 1.0 / 9007199254740992.0  # 2**-53


_S32 = np.uint64(32)
_LOW32 = np.uint64(0xFFFFFFFF)


def new_state(seed: int) -> np.ndarray:
    """A ``(1,)`` uint64 stream state for a seed (any int >= 0; taken modulo 2**64)."""
    return np.array([seed & ((1 << 64) - 1)], dtype=np.uint64)


@kernel
def _mix(z: np.ndarray) -> None:
    """splitmix64's finaliser on every element of ``z`` (uint64), in place."""
    z ^= z >> _S30
    z *= _M1
    z ^= z >> _S27
    z *= _M2
    z ^= z >> _S31


@kernel
def scan_hash(ranges: np.ndarray) -> int:
    """A 32-bit hash of a scan's own beams: ``ranges`` ``(N,)`` float64 m quantised to mm (no
    echo and infinities to fixed codes), so that float32 or float64 copies of one scan agree;
    a multiplicative (FNV-style) hash of the mm values' low 32 bits, modulo 2**32 (every product
    fits in 63 bits: the same integers in numba and in Python)."""
    h = 0x811C9DC5
    for k in range(ranges.shape[0]):
        v = ranges[k]
        if v != v:
            v = -1.0
        elif v == math.inf:
            v = -2.0
        elif v == -math.inf:
            v = -3.0
        v = np.rint(v * 1000.0)
        v = min(max(v, -2147483648.0), 2147483647.0)
        h = (h * 0x01000193 + (int(v) & 0xFFFFFFFF)) & 0xFFFFFFFF
    return h


@kernel
def scan_state(seed: int, scan: int) -> np.ndarray:
    """The ``(1,)`` stream state of one scan: splitmix64's finaliser of ``seed`` (the base seed,
    taken modulo 2**32) and ``scan`` (its 32-bit hash, :func:`scan_hash`)."""
    z = np.empty(1, dtype=np.uint64)
    z[0] = seed & 0xFFFFFFFF
    z <<= _S32
    z |= np.uint64(scan & 0xFFFFFFFF)
    _mix(z)
    return z


@kernel
def uniforms(state: np.ndarray, n: int) -> np.ndarray:
    """``(n,)`` float64 in ``[0, 1)`` (multiples of 2**-53) from ``state`` ``(1,)`` uint64,
    which advances by ``n`` draws."""
    z = np.arange(1, n + 1).astype(np.uint64)
    z *= _GAMMA
    z += state[0]
    if n > 0:
        state[0] = z[n - 1]
    _mix(z)
    return (z >> _S11).astype(np.float64) * _ULP
