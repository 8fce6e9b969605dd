"""The RANSAC draws: a splitmix64 stream of our own, the same numbers compiled or not.

numpy's Generator does not exist inside numba, and numba's ``np.random`` does not give numpy's
numbers when the JIT is off. This stream is whole-array ``uint64`` arithmetic (which wraps
modulo 2**64 silently in numpy and in numba alike), so the same state gives the same floats
under ``NUMBA_DISABLE_JIT=1`` as compiled.
"""

from __future__ import annotations

import numpy as np

from .jit import kernel

_GAMMA = np.uint64(0x9E3779B97F4A7C15)  # splitmix64's increment (2**64 / golden ratio)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30 = np.uint64(30)
_S27 = np.uint64(27)
_S31 = np.uint64(31)
_S11 = np.uint64(11)
_ULP = 1.0 / 9007199254740992.0  # 2**-53


_MASK = (1 << 64) - 1


def new_state(seed: int) -> np.ndarray:
    """A ``(1,)`` uint64 stream state for a seed (any int; taken modulo 2**64)."""
    return np.array([seed & _MASK], dtype=np.uint64)


def scan_state(seed: int, scan: int) -> np.ndarray:
    """The stream state of one scan: splitmix64's finaliser of ``seed`` (the base seed, int >=
    0) and ``scan`` (its 32-bit seed, :func:`~segmenter.methods.scan_seed`)."""
    z = ((seed << 32) | (scan & 0xFFFFFFFF)) & _MASK
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _MASK
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _MASK
    return new_state(z ^ (z >> 31))


@kernel
def uniforms(state: np.ndarray, n: int) -> np.ndarray:
    """``(n,)`` float64 in ``[0, 1)`` (multiples of 2**-53) from ``state`` ``(1,)`` uint64,
    which advances by ``n`` draws."""
    z = np.arange(1, n + 1).astype(np.uint64)
    z *= _GAMMA
    z += state[0]
    if n > 0:
        state[0] = z[n - 1]
    z ^= z >> _S30
    z *= _M1
    z ^= z >> _S27
    z *= _M2
    z ^= z >> _S31
    return (z >> _S11).astype(np.float64) * _ULP
