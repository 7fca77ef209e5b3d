"""The evolved decision network: (w, l, g, o) -> 3 sigmoid hidden units -> 1 sigmoid output."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import flax.linen as nn
from jax.flatten_util import ravel_pytree

from cdmjax.mechanisms.base import DecisionInputs

N_INPUTS, N_HIDDEN = 4, 3


class DecisionNetwork(nn.Module):
    """Feed-forward ANN of the paper (Fig. 3): sigmoid units with biases, 19 parameters."""

    hidden: int = N_HIDDEN

    @nn.compact
    def __call__(self, x):
        h = nn.sigmoid(nn.Dense(self.hidden, name="hidden")(x))
        return nn.sigmoid(nn.Dense(1, name="output")(h))[..., 0]


NETWORK = DecisionNetwork()
_TEMPLATE = NETWORK.init(jax.random.PRNGKey(0), jnp.zeros((N_INPUTS,)))
_, _UNRAVEL = ravel_pytree(_TEMPLATE)
N_GENES = int(ravel_pytree(_TEMPLATE)[0].size)


def genome_template():
    """A flax parameter pytree of the network's shape (for ravel/unravel and evosax)."""
    return _TEMPLATE


def unravel(genome: jnp.ndarray):
    """Flat genome (19,) -> flax parameters."""
    return _UNRAVEL(genome)


def ravel(params) -> jnp.ndarray:
    """Flax parameters -> flat genome (19,)."""
    return ravel_pytree(params)[0]


def network_output(genome: jnp.ndarray, features: jnp.ndarray) -> jnp.ndarray:
    """Network output in (0, 1) for input features (..., 4) = (w, l, g, o)."""
    return NETWORK.apply(unravel(genome), features)


def ann(key: jax.Array, x: DecisionInputs, genome: jnp.ndarray) -> jnp.ndarray:
    """ANN mechanism: the opinion is the network output rounded (>= 0.5 is White)."""
    return (network_output(genome, x.features()) >= 0.5).astype(jnp.int32)
