"""The paper's evolutionary algorithm as an evosax population-based algorithm.

Fitness-proportionate (roulette) parent selection, offspring replace the parents
(age-based survivor selection) except one unchanged elite, no crossover, each gene
mutated with probability 0.2 by U[-0.4, 0.4]; initial genes U[-0.5, 0.5]. The paper
gives only "a mutation rate of 0.2": the probability 0.2, the range 0.4 and the initial
range 0.5 are the author's released simulator's. `mutation="gaussian"` reads the rate as a step size instead: every gene mutated
by N(0, 0.2^2), which needs no value the paper does not give.

Like every evosax algorithm it minimises: pass the negated fitness, ``-F``. The
roulette needs F >= 0, so it selects on ``max(-fitness, 0)`` (uniformly when all
are zero). evosax's SimpleGA does truncation selection with Gaussian mutation, which
is not the paper's algorithm; hence this subclass with the same State/ask/tell shape.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from evosax.algorithms.population_based.base import (
    Params as BaseParams,
    PopulationBasedAlgorithm,
    State as BaseState,
)
from evosax.types import Fitness, Population


@struct.dataclass
class State(BaseState):
    population: Population
    fitness: Fitness  # as told: minimised, i.e. -F


INIT_RANGE = 0.5  # initial genes U[-0.5, 0.5]


@struct.dataclass
class Params(BaseParams):
    """mutation_rate: probability per gene; mutation_range: U[-r, r] added; init_range:
    initial genes U[-r, r] (used by cdmjax.evolution.loop.Evolution)."""

    mutation_rate: float = 0.2
    mutation_range: float = 0.4
    init_range: float = INIT_RANGE


MUTATIONS = ("uniform", "gaussian")


def initial_population(key: jax.Array, population_size: int, num_dims: int, init_range: float = INIT_RANGE):
    """Genes drawn from U[-init_range, init_range]."""
    return jax.random.uniform(key, (population_size, num_dims), minval=-init_range, maxval=init_range)


def roulette(key: jax.Array, score: jnp.ndarray, n: int) -> jnp.ndarray:
    """n parent indices drawn with probability proportional to score >= 0 (uniform if all 0)."""
    score = jnp.maximum(jnp.nan_to_num(score, nan=0.0), 0.0)
    total = jnp.sum(score)
    p = jnp.where(total > 0, score / jnp.where(total > 0, total, 1.0), 1.0 / score.shape[0])
    return jax.random.choice(key, score.shape[0], (n,), replace=True, p=p)


def mutate(key: jax.Array, genomes: jnp.ndarray, rate: float, scale: float) -> jnp.ndarray:
    """Add U[-scale, scale] to each gene with probability `rate`."""
    k_mask, k_delta = jax.random.split(key)
    mask = jax.random.uniform(k_mask, genomes.shape) < rate
    delta = jax.random.uniform(k_delta, genomes.shape, minval=-scale, maxval=scale)
    return genomes + jnp.where(mask, delta, 0.0)


def mutate_gaussian(key: jax.Array, genomes: jnp.ndarray, std: float) -> jnp.ndarray:
    """Add N(0, std^2) to every gene."""
    return genomes + std * jax.random.normal(key, genomes.shape)


class PaperGA(PopulationBasedAlgorithm):
    """Roulette selection, one elite, mutation-only GA (Kaiser 2024, Sec. 2.4)."""

    def __init__(self, population_size: int, solution, num_elites: int = 1, mutation: str = "uniform", **kwargs):
        """`mutation`: "uniform" (each gene with probability params.mutation_rate by
        U[-mutation_range, mutation_range]) or "gaussian" (every gene by
        N(0, mutation_rate^2))."""
        super().__init__(population_size, solution, **kwargs)
        if not 0 <= num_elites < population_size:
            raise ValueError(f"num_elites must be in [0, population_size), got {num_elites}")
        if mutation not in MUTATIONS:
            raise ValueError(f"unknown mutation {mutation!r}; known: {', '.join(MUTATIONS)}")
        self._num_elites = num_elites
        self.mutation = mutation

    @property
    def num_elites(self):
        return self._num_elites

    @property
    def _default_params(self) -> Params:
        return Params()

    def _init(self, key: jax.Array, params: Params) -> State:
        return State(
            population=jnp.full((self.population_size, self.num_dims), jnp.nan),
            fitness=jnp.full((self.population_size,), jnp.inf),
            best_solution=jnp.full((self.num_dims,), jnp.nan),
            best_fitness=jnp.inf,
            generation_counter=0,
        )

    def _ask(self, key: jax.Array, state: State, params: Params):
        k_sel, k_mut = jax.random.split(key)
        score = -state.fitness  # F >= 0
        parents = state.population[roulette(k_sel, score, self.population_size)]
        if self.mutation == "gaussian":
            offspring = mutate_gaussian(k_mut, parents, params.mutation_rate)
        else:
            offspring = mutate(k_mut, parents, params.mutation_rate, params.mutation_range)
        # elites (best by told fitness) stay unchanged in the first slots
        elite_idx = jnp.argsort(state.fitness)[: self.num_elites]
        offspring = offspring.at[: self.num_elites].set(state.population[elite_idx])
        return offspring, state

    def _tell(self, key, population, fitness, state: State, params: Params) -> State:
        return state.replace(population=population, fitness=fitness)
