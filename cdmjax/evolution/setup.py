"""An evolution experiment's setup: what defines it and is saved with its checkpoints.

Kept apart from the loop (cdmjax/evolution/loop.py) so that reading a setup, or the
paper's protocol sizes, needs no evolution library (evosax): the device check runs on
images with jax, flax, numpy and scipy only.
"""

from __future__ import annotations

import dataclasses

from cdmjax.config import get_preset, validate_difficulty, validate_duration
from cdmjax.evolution.fitness import VARIANTS, FitnessTask
from cdmjax.mechanisms.networks import PAPER_NETWORKS

# the paper network's mechanisms (cdmjax.mechanisms.networks has every evolvable network)
NETWORKS = PAPER_NETWORKS


@dataclasses.dataclass(frozen=True)
class EvolutionSetup:
    """Everything that defines an evolution experiment (saved with its checkpoints).

    Attributes:
        runs: independent evolutionary runs (batched together).
        generations: evaluated populations per run, the initial one included.
        population: genomes per generation.
        strategy: "paper_ga", "Open_ES_Adam" or the name of an evosax algorithm (e.g.
            "CMA_ES"); see make_strategy.
        seed: root seed.
        preset: model preset.
        patterns: random evaluation patterns (each also evaluated inverted).
        rho: difficulty of the evaluation patterns.
        duration: seconds per evaluation.
        fresh_environments: draw new evaluation patterns, poses and opinions each
            generation (shared by all genomes of a run's generation); False keeps one
            set per run for the whole evolution.
        fitness: the fitness variant (fitness.VARIANTS): "min" over the evaluations of
            the final fraction correct (the paper's), "mean", "late" / "late-mean"
            (the fraction correct averaged over the last `late_window` seconds) or
            "area" / "area-mean" (averaged over the whole evaluation).
        network: the network mechanism evolved: "ann", the paper's (by its decision
            table, the direct network where the table is unsure; the same decisions as
            "ann_direct", the network evaluated robot by robot), "ann_half_empty" (and
            its "ann_half_empty_direct"), "ann_table", the table alone, "ann_no_bias",
            the paper's network with another hidden size ("ann_hidden<H>"), or any
            network registered with mechanisms.register_network (cdmjax/mechanisms/networks.py).
        difficulties: evaluate at these rho* (P patterns and inverses each) instead of
            `rho` alone; () is the paper's single difficulty.
        durations: seconds per evaluation at each of `difficulties` (() for
            fitness.default_durations: `duration` scaled with HC2's consensus time).
        late_window: seconds averaged by the "late" variants.
        init_from: "" (the U[-0.5, 0.5] start) or the checkpoint.npz of another
            evolution with the same runs, population and strategy, whose last population
            (run by run) is this one's first generation, evaluated under this setup's
            task: a second stage (e.g. another fitness) that starts where the first ended.
            The file is read whenever the setup is loaded, a resume included.
        init_range: the first generation's genes are drawn from U[-r, r] (every
            strategy's common start; 0.5 by default, the author's released simulator's:
            the paper gives no range).
        mutation_range: the paper GA's mutation adds U[-r, r] to a gene (0.4 by default,
            the author's released simulator's; paper_ga only).
        mutation: the paper GA's mutation, "uniform" (each gene with probability 0.2 by
            U[-mutation_range, mutation_range], the default) or "gaussian" (the "mutation
            rate of 0.2" read as a step size: every gene by N(0, 0.2^2)); paper_ga only.
        reevaluate_elite: the paper GA's elite is evaluated again, in the generation's
            fresh environments, like every other genome (the default); False keeps the
            fitness it was selected with. paper_ga only.
    """

    runs: int = 10
    generations: int = 600
    population: int = 50
    strategy: str = "paper_ga"
    seed: int = 0
    preset: str = "paper"
    patterns: int = 3
    rho: float = 0.25
    duration: float = 200.0
    fresh_environments: bool = True
    fitness: str = "min"
    network: str = "ann"
    difficulties: tuple = ()
    durations: tuple = ()
    late_window: float = 50.0
    init_from: str = ""
    init_range: float = 0.5
    mutation_range: float = 0.4
    mutation: str = "uniform"
    reevaluate_elite: bool = True

    def __post_init__(self):  # lists from a JSON setup become tuples (the task is static)
        object.__setattr__(self, "difficulties", tuple(float(x) for x in self.difficulties))
        object.__setattr__(self, "durations", tuple(float(x) for x in self.durations))

    def validate(self) -> "EvolutionSetup":
        for name in ("runs", "generations", "population", "patterns"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.population < 2:
            raise ValueError(f"population must be >= 2, got {self.population}")
        validate_duration(self.duration)
        validate_difficulty(self.rho)
        if self.fitness not in VARIANTS:
            raise ValueError(f"unknown fitness {self.fitness!r}; known: {', '.join(VARIANTS)}")
        for r in self.difficulties:
            validate_difficulty(r)
        if self.durations and len(self.durations) != len(self.difficulties):
            raise ValueError(f"durations: one per difficulty ({len(self.difficulties)}), got {len(self.durations)}")
        for d in self.durations:
            validate_duration(d)
        shortest = min(d for _, d in self.task().levels)
        if VARIANTS[self.fitness][0] == "late" and not 0 < self.late_window <= shortest:
            raise ValueError(f"late_window must lie in (0, {shortest:g}] s (the shortest evaluation), "
                             f"got {self.late_window}")
        self.genome_size  # ValueError for a name that is not a network
        get_preset(self.preset)
        for name in ("init_range", "mutation_range"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        if self.mutation_range != EvolutionSetup.mutation_range and self.strategy != "paper_ga":
            raise ValueError(f"mutation_range is the paper GA's; strategy {self.strategy!r} has its own steps")
        if self.strategy != "paper_ga" and (self.mutation != "uniform" or not self.reevaluate_elite):
            raise ValueError(f"mutation and reevaluate_elite are the paper GA's; strategy {self.strategy!r} "
                             "has its own steps")
        from cdmjax.evolution.algorithms import make_strategy  # (evosax: not needed to read a setup)
        make_strategy(self.strategy, self.population, self.mutation, self.genome_size)
        return self

    @property
    def genome_size(self) -> int:
        """The evolved network's genome size (its parameter count)."""
        from cdmjax.mechanisms.networks import genome_size
        return genome_size(self.network)

    def task(self) -> FitnessTask:
        """The fitness task this setup evaluates."""
        return FitnessTask(patterns=self.patterns, rho=self.rho, duration=self.duration, aggregate=self.fitness,
                           mechanism=self.network, difficulties=self.difficulties, durations=self.durations,
                           late_window=self.late_window)
