"""The evolved decision network: (w, l, g, o) -> 3 sigmoid hidden units -> 1 sigmoid output."""

from __future__ import annotations

import functools

import flax.linen as nn
import jax
import jax.numpy as jnp
from jax.flatten_util import ravel_pytree

from cdmjax.mechanisms.base import DecisionInputs, make_inputs, pick

N_INPUTS, N_HIDDEN = 4, 3


class DecisionNetwork(nn.Module):
    """Feed-forward ANN of the paper (Fig. 3): sigmoid units with biases, 19 parameters."""

    hidden: int = N_HIDDEN

    @nn.compact
    def __call__(self, x):
        h = nn.sigmoid(nn.Dense(self.hidden, name="hidden")(x))
        return nn.sigmoid(nn.Dense(1, name="output")(h))[..., 0]


NETWORK = DecisionNetwork()
# (N_INPUTS + 1) weights and a bias per hidden unit, then N_HIDDEN + 1 for the output
# (tests/test_mechanisms.py checks it against the flax parameters).
N_GENES = N_HIDDEN * (N_INPUTS + 1) + N_HIDDEN + 1


@functools.cache
def _unravel_fn():
    """ravel_pytree's inverse for the network's parameters, built on first use (not at
    import, so that importing cdmjax does not start a JAX backend)."""
    template = NETWORK.init(jax.random.PRNGKey(0), jnp.zeros((N_INPUTS,)))
    return ravel_pytree(template)[1]


def unravel(genome: jnp.ndarray):
    """Flat genome (19,) -> flax parameters."""
    return _unravel_fn()(genome)


def ravel(params) -> jnp.ndarray:
    """Flax parameters -> flat genome (19,)."""
    return ravel_pytree(params)[0]


def network_output(genome: jnp.ndarray, features: jnp.ndarray) -> jnp.ndarray:
    """Network output in (0, 1) for input features (..., 4) = (w, l, g, o)."""
    return NETWORK.apply(unravel(genome), features)


def ann(key: jax.Array, x: DecisionInputs, genome: jnp.ndarray) -> jnp.ndarray:
    """ANN mechanism: the opinion is the network output rounded (>= 0.5 is White)."""
    return (network_output(genome, x.features()) >= 0.5).astype(jnp.int32)


def ann_half_empty(key: jax.Array, x: DecisionInputs, genome: jnp.ndarray) -> jnp.ndarray:
    """The ANN fed w = 0.5 instead of 0 when the queue is empty.

    With w = 0 an empty queue reads like a queue of Black opinions, the one input that
    is not mirrored when both colours are swapped (w -> 1 - w, g -> 1 - g, o -> 1 - o);
    0.5 makes the encoding colour-symmetric (an evolution variant, not the paper's).
    """
    return ann(key, x.replace(w=jnp.where(x.size > 0, x.w, 0.5).astype(x.w.dtype)), genome)


def table_inputs(queue_max: int) -> DecisionInputs:
    """Every decision input a queue of `queue_max` can give, in `table_index` order:
    |Q| = 0..queue_max, then its White count 0..|Q|, then g, then o (60 for the paper's
    4), built by make_inputs as the kernel builds them."""
    rows = [(size, white, g, o) for size in range(queue_max + 1) for white in range(size + 1)
            for g in (0, 1) for o in (0, 1)]
    queue = [[1] * white + [0] * (queue_max - white) for size, white, _, _ in rows]
    size, _, g, o = (list(c) for c in zip(*rows))
    return make_inputs(jnp.array(queue), jnp.array(size), jnp.array(g), jnp.array(o), queue_max)


def table_index(size, white, g, o):
    """Position of the input (|Q|, White count, g, o) in `table_inputs`' order."""
    return (size * (size + 1) // 2 + white) * 4 + 2 * g + o


def decision_table(genome: jnp.ndarray, queue_max: int) -> jnp.ndarray:
    """The ANN's decision (output >= 0.5) on every input of `table_inputs`, one bit per
    input, packed into uint32 words (2 for the paper's 60 inputs)."""
    bits = (network_output(genome, table_inputs(queue_max).features()) >= 0.5).astype(jnp.uint32)
    bits = jnp.pad(bits, (0, -bits.shape[0] % 32)).reshape(-1, 32)
    return jnp.sum(bits << jnp.arange(32, dtype=jnp.uint32), axis=1, dtype=jnp.uint32)


def ann_table(key: jax.Array, x: DecisionInputs, table: jnp.ndarray) -> jnp.ndarray:
    """The ANN as a lookup of its decision table (`decision_table`, computed once per run
    from the genome): the ANN's decision on every input, at the cost of a hand-coded rule.

    Not bit-identical to `ann`: the network evaluated on the table's 60 inputs and the
    network evaluated robot by robot inside the kernel may round a dot product
    differently (XLA's order of the sums depends on the batch around it), which flips the
    decision where the output lies within float32 rounding of 0.5.
    """
    white = jnp.round(x.w * x.size).astype(jnp.int32)
    idx = table_index(x.size, white, x.g.astype(jnp.int32), x.o.astype(jnp.int32))
    word = pick(table, idx >> 5)
    return ((word >> (idx & 31).astype(jnp.uint32)) & 1).astype(jnp.int32)
