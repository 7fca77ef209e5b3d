"""A researcher's own network for the tests (`--import custom_network`): a perceptron of
the four decision features, 5 parameters."""

import flax.linen as nn

from cdmjax import mechanisms


class Perceptron(nn.Module):
    """sigmoid(a . (w, l, g, o) + b)."""

    @nn.compact
    def __call__(self, x):
        return nn.sigmoid(nn.Dense(1)(x))[..., 0]


mechanisms.register_network("test_perceptron", Perceptron(), overwrite=True)
