"""The evolved decision network: (w, l, g, o) -> 3 sigmoid hidden units -> 1 sigmoid output."""

from __future__ import annotations

import functools

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from jax.flatten_util import ravel_pytree

from cdmjax.mechanisms.base import DecisionInputs
from cdmjax.mechanisms.table import lookup, pack, table_inputs

N_INPUTS, N_HIDDEN = 4, 3
# Every product of the network in true float32 (a GPU's default may round to TensorFloat-32,
# under which unsure_inputs' bound, made for float32 sums, would not hold; a CPU computes
# float32 either way).
FLOAT32 = jax.lax.Precision.HIGHEST


class DecisionNetwork(nn.Module):
    """Feed-forward ANN of the paper (Fig. 3): sigmoid units with biases, 19 parameters."""

    hidden: int = N_HIDDEN

    @nn.compact
    def __call__(self, x):
        h = nn.sigmoid(nn.Dense(self.hidden, name="hidden", precision=FLOAT32)(x))
        return nn.sigmoid(nn.Dense(1, name="output", precision=FLOAT32)(h))[..., 0]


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


@functools.cache
def _bias_mask() -> np.ndarray:
    """(N_GENES,) float32: 0 at the genome's bias genes, 1 at its weights (in ravel's
    order; a NumPy constant, so that it can be cached whatever trace first asks for it)."""
    template = jax.eval_shape(lambda: NETWORK.init(jax.random.PRNGKey(0), jnp.zeros((N_INPUTS,))))
    leaves = jax.tree_util.tree_flatten_with_path(template)[0]
    return np.concatenate([np.full(int(np.prod(leaf.shape)), 0.0 if path[-1].key == "bias" else 1.0, np.float32)
                           for path, leaf in leaves])


def without_biases(genome: jnp.ndarray) -> jnp.ndarray:
    """The genome with its 4 bias genes set to 0: the 15-weight network without bias
    terms. Its bias genes still mutate but act on nothing, so evolving these genomes
    under per-gene mutation is evolving the 15 weights alone."""
    return genome * _bias_mask()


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
    return ann(key, _half_empty(x), genome)


def ann_no_bias(key: jax.Array, x: DecisionInputs, genome: jnp.ndarray) -> jnp.ndarray:
    """The ANN without bias terms (15 weights: `without_biases`), an evolution variant."""
    return ann(key, x, without_biases(genome))


def _half_empty(x: DecisionInputs) -> DecisionInputs:
    """`x` with w = 0.5 where the queue is empty (what `ann_half_empty` feeds)."""
    return x.replace(w=jnp.where(x.size > 0, x.w, 0.5).astype(x.w.dtype))


def _table_features(queue_max: int, half_empty: bool = False) -> jnp.ndarray:
    """(entries, 4) features of every `table_inputs` entry, as `ann` (or, with
    `half_empty`, `ann_half_empty`) feeds them to the network."""
    x = table_inputs(queue_max)
    return (_half_empty(x) if half_empty else x).features()


def decision_table(genome: jnp.ndarray, queue_max: int, half_empty: bool = False) -> jnp.ndarray:
    """The ANN's decision (output >= 0.5) on every input of `table_inputs`, packed as
    `table.pack` does: what the mechanism "ann_table" (`table.lookup` of it) decides by.

    Not bit-identical to the "ann" mechanism by construction: the network evaluated on
    the table's 60 inputs and the network evaluated robot by robot inside the kernel
    may round a dot product differently (XLA's order of the sums depends on the batch
    around it), which would flip the decision where the output lies within float32
    rounding of 0.5. `unsure_inputs` says where; "ann" builds this table and falls
    back to the robot-by-robot network for a batch where some run's table is unsure."""
    return _packed_decisions(genome, _table_features(queue_max, half_empty))


def _packed_decisions(genome: jnp.ndarray, features: jnp.ndarray) -> jnp.ndarray:
    return pack(network_output(genome, features) >= 0.5)


# What any float32 evaluation of the network may differ by (Higham, Accuracy and
# Stability of Numerical Algorithms, Sec. 3.1: a sum of n products in any order, with or
# without fused multiply-adds, is within gamma_n of the sum of their absolute values).
_U = 2.0**-24  # float32 unit roundoff


def _gamma(n: int) -> float:
    return n * _U / (1 - n * _U)


SIGMOID_ERROR = 4e-7  # allowed absolute error of a float32 sigmoid (XLA CPU's: at most 8.8e-8, measured)
# |z| beyond which a sigmoid that accurate is >= 0.5 iff z > 0: sigmoid(z) - 0.5 ~ z / 4
# = 2 SIGMOID_ERROR there.
THRESHOLD_MARGIN = 8 * SIGMOID_ERROR


def unsure_inputs(genome: jnp.ndarray, features: jnp.ndarray) -> jnp.ndarray:
    """(...,) bool: the inputs (features (..., 4)) on which two float32 evaluations of
    the network, with their sums in any order, might not both give output >= 0.5 or
    both below it. Elsewhere every evaluation decides alike, the kernel's robot by
    robot and the decision table's.

    A hidden pre-activation is a sum of 5 products (4 inputs and the bias), the output
    z of 4, each within gamma_n of its absolute sum; the hidden sigmoid (slope <= 1/4)
    passes on its input's error plus SIGMOID_ERROR; two evaluations of z then differ by
    at most twice the bound, and the decision is the same when |z| exceeds that (times
    2, for the bound's own rounding) plus THRESHOLD_MARGIN."""
    p = unravel(genome)["params"]
    w1, b1 = p["hidden"]["kernel"], p["hidden"]["bias"]  # (4, 3), (3,)
    w2, b2 = p["output"]["kernel"][:, 0], p["output"]["bias"][0]  # (3,), ()
    dot = functools.partial(jnp.matmul, precision=FLOAT32)
    h = nn.sigmoid(dot(features, w1) + b1)
    err_h = 0.25 * _gamma(5) * (dot(jnp.abs(features), jnp.abs(w1)) + jnp.abs(b1)) + SIGMOID_ERROR
    z = dot(h, w2) + b2
    err_z = dot(err_h, jnp.abs(w2)) + _gamma(4) * (dot(jnp.abs(h) + err_h, jnp.abs(w2)) + jnp.abs(b2))
    return jnp.abs(z) <= 2 * (2 * err_z) + THRESHOLD_MARGIN


@struct.dataclass
class SureTable:
    """A network's packed decision table and whether any entry of it is unsure."""

    table: jnp.ndarray  # (2,) uint32, table.pack's words
    unsure: jnp.ndarray  # () bool


def sure_table(genome: jnp.ndarray, queue_max: int, half_empty: bool = False) -> SureTable:
    """`decision_table` and whether `unsure_inputs` holds on any of its entries."""
    features = _table_features(queue_max, half_empty)
    return SureTable(_packed_decisions(genome, features), jnp.any(unsure_inputs(genome, features)))


def lookup_sure(key: jax.Array, x: DecisionInputs, prepared: SureTable) -> jnp.ndarray:
    """`table.lookup` of a SureTable's table."""
    return lookup(key, x, prepared.table)


def table_unsure(prepared: SureTable) -> jnp.ndarray:
    """Whether a SureTable is unsure (the `Mechanism.unsure` of the table networks)."""
    return prepared.unsure
