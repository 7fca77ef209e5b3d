"""The model's own numerics, the same on every backend: the counter hash and its
uniforms, sine and cosine, and the pick of one entry of a short array.

A leaf module (it imports JAX alone), so that the simulator, the mechanisms and the
backends' forms may all use it. Each function is elementwise over the batch, the form
XLA vectorises on every backend:

- `threefry2x32`: Threefry-2x32 (the hash behind jax.random), written out round by round;
- `to_uniform`, `uniform`, `split_uniform`: uniforms from its bits, as jax.random makes them;
- `sincos`: sin and cos as float32 polynomials (XLA's CPU backend lowers `jnp.sin` and
  `jnp.cos` to one scalar libm call per element, about 7 ns each here, which made
  trigonometry about half of a simulation step). This is the Cephes `sinf`/`cosf`
  scheme: reduction by pi/2 in three parts (Cody-Waite), minimax polynomials on
  [-pi/4, pi/4], quadrant selection; about 25 multiply-adds for both values. Absolute
  error below 2e-7 for |x| <= 100 (tests/test_trig.py);
- `pick`: values[idx] of a short array by selects.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

TWO_PI = np.float32(2 * np.pi)

_TWO_OVER_PI = 0.636619772367581343
# pi/2 = _P1 + _P2 + _P3, each exactly representable with few enough bits that k * _Pi is exact.
_P1, _P2, _P3 = 1.5703125, 4.837512969970703125e-4, 7.54978995489188216e-8


def sincos(x: jnp.ndarray) -> tuple[jnp.ndarray, jnp.ndarray]:
    """(sin x, cos x) of a float32 array."""
    x = jnp.asarray(x, jnp.float32)
    k = jnp.round(x * _TWO_OVER_PI)
    r = ((x - k * _P1) - k * _P2) - k * _P3
    z = r * r
    sin_r = r + r * z * (-1.6666654611e-1 + z * (8.3321608736e-3 + z * -1.9515295891e-4))
    cos_r = 1.0 - 0.5 * z + z * z * (4.166664568298827e-2 + z * (-1.388731625493765e-3 + z * 2.443315711809948e-5))
    q = k.astype(jnp.int32) & 3
    swap = (q & 1) == 1
    s = jnp.where(swap, cos_r, sin_r)
    c = jnp.where(swap, sin_r, cos_r)
    s = jnp.where(q >= 2, -s, s)
    c = jnp.where((q == 1) | (q == 2), -c, c)
    return s, c


_ROTATIONS = ((13, 15, 26, 6), (17, 29, 16, 24))


def threefry2x32(k1, k2, x1, x2):
    """Threefry-2x32 (20 rounds, Salmon et al. 2011), elementwise over broadcastable
    uint32 arrays: the hash of jax.random's default generator, bit for bit (tested
    against its primitive).

    Written out, round by round: one elementwise computation on every backend (XLA's
    CPU lowering of the primitive is a rolled loop of five iterations, a separate kernel
    each, which took 14 % of a simulation step; unrolled, the hash fuses with its users).
    """
    k1, k2, x1, x2 = (jnp.asarray(v, jnp.uint32) for v in (k1, k2, x1, x2))
    ks = (k1, k2, k1 ^ k2 ^ jnp.uint32(0x1BD11BDA))
    x1, x2 = x1 + ks[0], x2 + ks[1]
    for i in range(5):
        for r in _ROTATIONS[i % 2]:
            x1 = x1 + x2
            x2 = ((x2 << jnp.uint32(r)) | (x2 >> jnp.uint32(32 - r))) ^ x1
        x1 = x1 + ks[(i + 1) % 3]
        x2 = x2 + ks[(i + 2) % 3] + jnp.uint32(i + 1)
    return x1, x2


def key_words(key: jax.Array):
    """The two uint32 words of a key or a batch of keys (typed or raw (..., 2)), each (*batch)."""
    data = jax.random.key_data(key) if jnp.issubdtype(key.dtype, jax.dtypes.prng_key) else key
    data = jnp.asarray(data, jnp.uint32)
    return data[..., 0], data[..., 1]


def to_uniform(bits: jnp.ndarray) -> jnp.ndarray:
    """uint32 bits -> float32 uniform in [0, 1) (the 23 high bits, as jax.random.uniform)."""
    one = jax.lax.bitcast_convert_type((bits >> 9) | jnp.uint32(0x3F800000), jnp.float32)
    return one - 1.0


def uniform(key: jax.Array) -> jnp.ndarray:
    """`jax.random.uniform(key)` (one float32 in [0, 1), the default threefry generator)
    of a raw (2,) uint32 key, bit for bit (tested): what the built-in rules that draw at
    their decision (VM, DC) use."""
    k1, k2 = key_words(key)
    b1, b2 = threefry2x32(k1, k2, jnp.uint32(0), jnp.uint32(0))
    return to_uniform(b1 ^ b2)


def split_uniform(u: jnp.ndarray):
    """One uniform -> (fair coin in {-1, +1}, fresh uniform in [0, 1))."""
    high = u >= 0.5
    return jnp.where(high, 1.0, -1.0), jnp.where(high, 2 * u - 1, 2 * u)


def pick(values: jnp.ndarray, idx) -> jnp.ndarray:
    """values[idx] for a (Q,) array and an index in [0, Q) (clamped), by Q selects: in
    the kernel a gather is one scalar load per robot, selects stay vectorised over
    swarms (a rule that picks a queue entry should use this)."""
    out = jnp.broadcast_to(values[-1], jnp.shape(idx))
    for q in range(values.shape[-1] - 2, -1, -1):
        out = jnp.where(idx <= q, values[q], out)
    return out
