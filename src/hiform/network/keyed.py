"""The counter-based random generator of the network model: a draw is a hash of its key.

``keyed_uniform(seed, stream, sender, receiver, index)`` is a uniform number in [0, 1) that
depends on nothing but its key, so the simulator, a batch and every process of the per-drone
runtime draw the same number for the same message without sharing a generator's state. The hash is
Chris Wellons' ``lowbias32`` (two multiply-xorshift rounds on 32-bit words), chained over the key's
words; two chains give the 53 bits of a double. It is a statistical generator, not a
cryptographic one. The arithmetic masks every product to 32 bits, so the compiled function and the
plain Python one (``NUMBA_DISABLE_JIT=1``, or the runtime without Numba) agree bit for bit.

Streams: :data:`LOSS`, :data:`JITTER`, :data:`BURST` (the Gilbert-Elliott move) per message, and
:data:`PHASE` per drone (sender = receiver = the drone, index 0).
"""

from __future__ import annotations

from hiform._jit import njit

__all__ = ["keyed_uniform", "LOSS", "JITTER", "BURST", "PHASE"]

LOSS = 1
JITTER = 2
BURST = 3
PHASE = 4

_M32 = 0xFFFFFFFF


@njit(inline="always")
def _lowbias32(x):
    x = x & _M32
    x ^= x >> 16
    x = (x * 0x7FEB352D) & _M32
    x ^= x >> 15
    x = (x * 0x846CA68B) & _M32
    x ^= x >> 16
    return x


@njit(inline="always")
def _chain(h, word):
    return _lowbias32(h ^ (word & _M32))


@njit
def keyed_uniform(seed, stream, sender, receiver, index):
    """Uniform draw in [0, 1) keyed by ``(seed, stream, sender, receiver, index)`` (integers >= 0;
    ``seed`` and ``index`` may use 64 bits, the others 32).

    >>> keyed_uniform(1, 1, 0, 4, 17) == keyed_uniform(1, 1, 0, 4, 17)
    True
    >>> 0.0 <= keyed_uniform(2, 1, 0, 4, 17) < 1.0
    True
    """
    seed = int(seed)
    index = int(index)
    h = _lowbias32(0x9E3779B9 ^ (seed & _M32))
    h = _chain(h, seed >> 32)
    h = _chain(h, stream)
    h = _chain(h, sender)
    h = _chain(h, receiver)
    h = _chain(h, index)
    hi = _chain(h, index >> 32)
    lo = _chain(hi, 0x85EBCA6B)
    return ((hi >> 5) * 67108864.0 + (lo >> 6)) * (1.0 / 9007199254740992.0)
