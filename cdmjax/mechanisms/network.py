"""The evolved decision network: (w, l, g, o) -> 3 sigmoid hidden units -> 1 sigmoid output."""

from __future__ import annotations

import functools

import flax.linen as nn
import jax
import jax.numpy as jnp
from jax.flatten_util import ravel_pytree

from cdmjax.mechanisms.base import DecisionInputs
from cdmjax.mechanisms.table import pack, table_inputs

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


def decision_table(genome: jnp.ndarray, queue_max: int) -> jnp.ndarray:
    """The ANN's decision (output >= 0.5) on every input of `table_inputs`, packed as
    `table.pack` does: what the mechanism "ann_table" (`table.lookup` of it) decides by.

    Not bit-identical to the "ann" mechanism by construction: the network evaluated on
    the table's 60 inputs and the network evaluated robot by robot inside the kernel
    may round a dot product differently (XLA's order of the sums depends on the batch
    around it), which would flip the decision where the output lies within float32
    rounding of 0.5 (no such case found: tests/test_mechanisms.py, README)."""
    return pack(network_output(genome, table_inputs(queue_max).features()) >= 0.5)
