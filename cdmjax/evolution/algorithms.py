"""The evolution algorithms by name: the paper's GA, Open_ES with Adam, and every evosax algorithm.

Kept apart from the loop so that a setup can check its strategy (setup.py) without the
loop, and the loop and the setup import each other nowhere.
"""

from __future__ import annotations

import jax.numpy as jnp

from cdmjax.evolution import paper_ga
from cdmjax.mechanisms.network import N_GENES

# Open_ES with Adam instead of evosax's default plain SGD at 1e-3 (which moves the mean
# about 0.1 per gene in 100 generations); the learning rate 0.01 is Salimans et al.'s
# (2017) OpenAI-ES setting. Everything else stays evosax's default (std 1.0, antithetic
# sampling, centred ranks).
OPEN_ES_ADAM_LEARNING_RATE = 0.01
EXTRA_STRATEGIES = ("paper_ga", "Open_ES_Adam")


def strategy_names() -> list[str]:
    """Names accepted by make_strategy: this project's and every evosax algorithm."""
    from evosax.algorithms import algorithms
    return [*EXTRA_STRATEGIES, *sorted(algorithms)]


def make_strategy(name: str, population: int, mutation: str = "uniform", genome_size: int = N_GENES):
    """The named algorithm over flat genomes of `genome_size` (the paper network's by
    default), with its default params.

    "paper_ga" is the paper's GA (paper_ga.PaperGA, with its `mutation`), "Open_ES_Adam" evosax's Open_ES
    with optax.adam(OPEN_ES_ADAM_LEARNING_RATE); any other name is an evosax algorithm.
    """
    template = jnp.zeros((genome_size,))
    if name == "paper_ga":
        return paper_ga.PaperGA(population, template, mutation=mutation)
    from evosax.algorithms import algorithms
    if name == "Open_ES_Adam":
        import optax
        if population % 2:
            raise ValueError(f"Open_ES_Adam samples antithetic pairs: population must be even, got {population}")
        return algorithms["Open_ES"](population_size=population, solution=template,
                                     optimizer=optax.adam(learning_rate=OPEN_ES_ADAM_LEARNING_RATE))
    if name not in algorithms:
        raise ValueError(f"unknown strategy {name!r}; known: {', '.join(strategy_names())}")
    return algorithms[name](population_size=population, solution=template)
