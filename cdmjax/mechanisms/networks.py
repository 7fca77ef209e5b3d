"""Networks that `evolve` can evolve: the paper's 4-3-1 network and its variants, the same
network with another hidden size, and any flax module of the decision inputs a
researcher registers.

A network maps the features (w, l, g, o) (..., 4) to an output (...); a robot turns
White where the output is at least the network's threshold. Its genome is its flax
parameters raveled (jax.flatten_util), so its size is the module's parameter count.
`register_network(name, module)` registers two mechanisms: `name`, deciding by the
network's decision table (built from the genome once per run: every rule of this model
decides on one of a few inputs, 60 with a 4-entry queue, so the table is the network),
and `name + "_direct"`, the network evaluated robot by robot. The two decide alike
except where an output lies within float32 rounding of the threshold (the table's evaluation and the kernel's may
sum in other orders); the paper's "ann" guards that case with a fallback of its own
(cdmjax/mechanisms/network.py), a registered module does not.
"""

from __future__ import annotations

import dataclasses
import functools
import re

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from cdmjax.mechanisms import registry
from cdmjax.mechanisms.base import DecisionInputs, Mechanism
from cdmjax.mechanisms.network import N_GENES, N_INPUTS, DecisionNetwork
from cdmjax.mechanisms.table import lookup, pack, table_inputs

# the paper network's mechanisms, all over the same 19 genes
PAPER_NETWORKS = ("ann", "ann_half_empty", "ann_table", "ann_direct", "ann_half_empty_direct", "ann_no_bias",
                  "ann_no_bias_direct")
HIDDEN_PREFIX = "ann_hidden"  # ann_hidden<H>: the paper's network with H hidden units
_HIDDEN = re.compile(rf"^{HIDDEN_PREFIX}(\d+)(_direct)?$")


@dataclasses.dataclass(frozen=True)
class Network:
    """A registered network: its module, genome size and decision threshold."""

    name: str
    module: nn.Module
    genome_size: int
    threshold: float = 0.5

    @functools.cached_property
    def _unravel(self):
        template = self.module.init(jax.random.PRNGKey(0), jnp.zeros((N_INPUTS,)))
        return ravel_pytree(template)[1]

    def unravel(self, genome: jnp.ndarray):
        """Flat genome -> the module's parameters."""
        return self._unravel(genome)

    def output(self, genome: jnp.ndarray, features: jnp.ndarray) -> jnp.ndarray:
        """The network's output for features (..., 4)."""
        return self.module.apply(self.unravel(genome), features)

    def decide(self, key: jax.Array, x: DecisionInputs, genome: jnp.ndarray) -> jnp.ndarray:
        """One robot's decision, the network evaluated on its inputs."""
        return (self.output(genome, x.features()) >= self.threshold).astype(jnp.int32)

    def table(self, genome: jnp.ndarray, queue_max: int) -> jnp.ndarray:
        """The network's decision on every input (table.table_inputs), packed."""
        return pack(self.output(genome, table_inputs(queue_max).features()) >= self.threshold)


_NETWORKS: dict[str, Network] = {}


def parameter_count(module: nn.Module) -> int:
    """The number of parameters of `module` on the 4 decision features (no compute)."""
    shapes = jax.eval_shape(lambda: module.init(jax.random.PRNGKey(0), jnp.zeros((N_INPUTS,))))
    return int(sum(np.prod(leaf.shape) for leaf in jax.tree_util.tree_leaves(shapes)))


def register_network(name: str, module: nn.Module, threshold: float = 0.5, overwrite: bool = False) -> Mechanism:
    """Register `module` as the mechanisms `name` (by its decision table) and `name +
    "_direct"` (robot by robot), evolvable by `evolve --network name`; return `name`'s."""
    if not re.fullmatch(r"[A-Za-z0-9_.-]+", name) or name.endswith("_direct"):
        raise ValueError(f"network name {name!r}: letters, digits and _.- only, not ending in _direct")
    net = Network(name, module, parameter_count(module), float(threshold))
    direct = registry.register(Mechanism(f"{name}_direct", net.decide), overwrite=overwrite)
    table = registry.register(Mechanism(name, lookup, prepare=net.table), overwrite=overwrite)
    _NETWORKS[name] = _NETWORKS[direct.name] = net
    return table


def network(name: str) -> Network:
    """The registered network `name` (or its `_direct` twin); ValueError for another name."""
    if name in _NETWORKS or ensure(name):
        return _NETWORKS[name]
    raise ValueError(f"{name!r} is not a registered network (mechanisms.register_network, or ann_hidden<H>)")


def hidden_network(hidden: int) -> str:
    """The name of the paper's network with `hidden` sigmoid hidden units (registered on
    first use); ValueError for fewer than one."""
    if int(hidden) != hidden or hidden < 1:
        raise ValueError(f"hidden size must be a whole number >= 1, got {hidden}")
    name = f"{HIDDEN_PREFIX}{int(hidden)}"
    if name not in _NETWORKS:
        register_network(name, DecisionNetwork(hidden=int(hidden)))
    return name


@registry.known_by_name
def ensure(name: str) -> bool:
    """Register `name` if it is a network known by its name alone (ann_hidden<H>, and its
    _direct); whether it is one."""
    m = _HIDDEN.match(name)
    if m is None:
        return False
    hidden_network(int(m.group(1)))
    return True


def evolvable(name: str) -> bool:
    """Whether `name` is an evolvable network (the paper's, or registered)."""
    return name in PAPER_NETWORKS or name in _NETWORKS or ensure(name)


def genome_size(name: str) -> int:
    """The genome size of the network `name`; ValueError for one that is not a network."""
    if name in PAPER_NETWORKS:
        return N_GENES
    if name in _NETWORKS or ensure(name):
        return _NETWORKS[name].genome_size
    known = [*PAPER_NETWORKS, *sorted(_NETWORKS), f"{HIDDEN_PREFIX}<H>"]
    raise ValueError(f"unknown network {name!r}; known: {', '.join(known)} (or one registered with "
                     "mechanisms.register_network, in a module given to --import)")
