"""Evolve decision networks (the paper's protocol by default: 10 runs x 600 generations x 50).

    python -m experiments.evolve                                   # the paper's protocol
    python -m experiments.evolve --runs 2 --generations 20 --out results/evo_small
    python -m experiments.evolve --out results/evo_small --resume  # continue after a stop

Writes into --out: setup.json, log.csv (run, generation, best_fitness, mean_fitness,
min_fitness, wall_s: the generation's wall time in seconds, the same for every run of
a generation; the first generation's includes compilation; unsure_genomes: how many of
the run's genomes the network's decision table was unsure of, each evaluated again by
the direct network, empty for a network without that fallback), checkpoint.npz (the whole
state, every --checkpoint-every generations), snapshots/best_gen{G:04d}.json (each run's
best genome every --snapshot-every generations) and, at the end, best_individuals.json
(the best genome of each run's last generation; format in
cdmjax/evolution/individuals.py), which the benchmark and the analysis read from the
folder. A resumed run is bit-identical to an uninterrupted one.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import jax
import numpy as np

from cdmjax.commands._flags import HelpFormatter, add_import, import_modules, renamed
from cdmjax import io
from cdmjax.config import PRESET_HELP, preset_flag
from cdmjax.evolution.individuals import FILENAME, save_individuals
from cdmjax.evolution.fitness import VARIANTS
from cdmjax.evolution.loop import (Evolution, EvolutionSetup, load_checkpoint, save_checkpoint,
                                   strategy_names)

LOG_FIELDS = ["run", "generation", "best_fitness", "mean_fitness", "min_fitness", "wall_s", "unsure_genomes"]


def parser() -> argparse.ArgumentParser:
    """The flags of `cdmjax evolve`."""
    p = argparse.ArgumentParser(prog="cdmjax evolve", description=__doc__,
                                formatter_class=HelpFormatter)
    d = EvolutionSetup()
    p.add_argument("--runs", type=int, default=d.runs, help=f"independent runs (default {d.runs})")
    p.add_argument("--generations", type=int, default=d.generations,
                   help=f"generations, the initial one included (default {d.generations})")
    p.add_argument("--population", type=int, default=d.population, help=f"genomes (default {d.population})")
    p.add_argument("--strategy", default=d.strategy,
                   help="paper_ga (default, the paper's GA), Open_ES_Adam (evosax's Open_ES with Adam, "
                        "learning rate 0.01) or an evosax algorithm name, e.g. CMA_ES, Open_ES, SimpleGA; "
                        "every strategy starts from the same U[-0.5, 0.5] population (a distribution-based "
                        "one centred on its best genome)")
    p.add_argument("--seed", type=int, default=d.seed, help="the evolution's seed (its runs, settings and keys)")
    p.add_argument("--preset", default=d.preset, type=preset_flag, help="model preset: " + PRESET_HELP)
    p.add_argument("--patterns", type=int, default=d.patterns,
                   help=f"evaluation patterns, each also run inverted (default {d.patterns})")
    p.add_argument("--difficulty", type=float, default=d.rho,
                   help=f"difficulty rho* of the evaluation patterns (default {d.rho:g}, the paper's)")
    p.add_argument("--duration", type=float, default=d.duration, help=f"seconds per evaluation (default {d.duration:g})")
    p.add_argument("--fitness", default=d.fitness, choices=list(VARIANTS),
                   help="F of a genome from its evaluations: min (the paper's, default: the lowest fraction "
                        "of robots correct at the end of an evaluation), mean (their mean), late (the lowest "
                        "fraction correct averaged over the last --late-window seconds of an evaluation), "
                        "late-mean (the mean of those), area (the lowest fraction correct averaged "
                        "over the whole evaluation: the area under its curve over the duration, so a swarm "
                        "right sooner scores more), area-mean (the mean of those)")
    p.add_argument("--late-window", type=float, default=d.late_window,
                   help=f"seconds averaged by the late variants (default {d.late_window:g})")
    p.add_argument("--difficulties", default="",
                   help="evaluate at these rho*, e.g. 0.25,0.52,0.67,0.82 (P patterns and their inverses "
                        "each; default: --difficulty alone, the paper's)")
    p.add_argument("--durations", default="",
                   help="seconds per evaluation at each of --difficulties (default: --duration scaled with "
                        "HC2's mean consensus time, 200, 280, 350, 430 s at the paper's four: as many "
                        "consensus times at every difficulty as the paper's 200 s at 0.25)")
    p.add_argument("--network", default=None,
                   help="ann (the paper's), ann_half_empty (w = 0.5 instead of 0 when the queue "
                        "is empty: a colour-symmetric input), ann_table (the ANN looked up in its decision "
                        "table, built once per run: faster, and equal to ann except where an output lies "
                        "within float32 rounding of 0.5), ann_no_bias (its bias genes read as 0), "
                        "ann_hidden<H> (H hidden units, as --hidden) or a network registered with "
                        f"mechanisms.register_network in a module given to --import (default {d.network})")
    p.add_argument("--hidden", type=int, default=None,
                   help="the paper's network with this many hidden units (--network ann_hidden<H>; the "
                        "paper's has 3)")
    add_import(p)
    p.add_argument("--start-from", default="",
                   help="start from the last population of another evolution (its checkpoint.npz, or the "
                        "folder holding it; same --runs, --population and --strategy) instead of the "
                        "U[-0.5, 0.5] one: a second stage under another fitness, say")
    renamed(p, "--rho", "--difficulty", type=float)
    renamed(p, "--init-from", "--start-from")
    renamed(p, "--evolved", "--start-from")
    p.add_argument("--init-range", type=float, default=d.init_range,
                   help=f"first generation's genes from U[-r, r] (default {d.init_range:g}, the author's released "
                        "simulator's; the paper gives no range)")
    p.add_argument("--mutation-range", type=float, default=d.mutation_range,
                   help=f"paper_ga's mutation adds U[-r, r] to a gene (default {d.mutation_range:g}, the author's "
                        "released simulator's; the paper gives only 'a mutation rate of 0.2')")
    p.add_argument("--mutation", default=d.mutation, choices=["uniform", "gaussian"],
                   help="paper_ga's mutation: uniform (default: each gene with probability 0.2 by U[-r, r], "
                        "r = --mutation-range) or gaussian (every gene by N(0, 0.2^2): the paper's "
                        "'mutation rate of 0.2' read as a step size)")
    p.add_argument("--keep-elite-fitness", action="store_true",
                   help="paper_ga's elite keeps the fitness it was selected with (default: evaluated again "
                        "in each generation's environments like every genome); the log's best_fitness is then "
                        "that kept value")
    p.add_argument("--fixed-environments", action="store_true",
                   help="keep one set of evaluation environments per run (default: new ones each generation)")
    p.add_argument("--checkpoint-every", type=int, default=10, help="generations between checkpoints (default 10)")
    p.add_argument("--snapshot-every", type=int, default=50,
                   help="generations between snapshots of each run's best genome (default 50)")
    p.add_argument("--out", default="results/evolution", help="output folder (default results/evolution)")
    p.add_argument("--resume", action="store_true", help="continue from the checkpoint in --out")
    return p


def parse_args(argv=None):
    return parser().parse_args(argv)


def _floats(text: str, flag: str) -> tuple:
    try:
        return tuple(float(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise ValueError(f"{flag} takes comma-separated numbers, got {text!r}") from None


def setup_from_args(args) -> EvolutionSetup:
    """The EvolutionSetup of parsed arguments (not yet validated)."""
    return EvolutionSetup(runs=args.runs, generations=args.generations, population=args.population,
                          strategy=args.strategy, seed=args.seed, preset=args.preset, patterns=args.patterns,
                          rho=args.difficulty, duration=args.duration, fresh_environments=not args.fixed_environments,
                          fitness=args.fitness, network=args.network or EvolutionSetup.network,
                          difficulties=_floats(args.difficulties, "--difficulties"),
                          durations=_floats(args.durations, "--durations"), late_window=args.late_window,
                          init_from=_checkpoint_path(args.start_from), init_range=args.init_range,
                          mutation_range=args.mutation_range, mutation=args.mutation,
                          reevaluate_elite=not args.keep_elite_fitness)


def _checkpoint_path(text: str) -> str:
    """--start-from as the path of a checkpoint file (a folder means its checkpoint.npz)."""
    if not text:
        return ""
    path = Path(text)
    return str(path / "checkpoint.npz" if path.is_dir() else path)


def main(argv=None) -> int:
    args = parse_args(argv)
    out = Path(args.out)
    ckpt = out / "checkpoint.npz"
    try:
        import_modules(args.imports)
        if args.hidden is not None:
            if args.network is not None:
                raise ValueError("--hidden and --network name the network twice: give one")
            from cdmjax.mechanisms.networks import hidden_network
            args.network = hidden_network(args.hidden)
        setup = setup_from_args(args)
        if args.strategy not in strategy_names():
            raise ValueError(f"unknown strategy {args.strategy!r}; known: {', '.join(strategy_names())}")
        if args.checkpoint_every < 1:
            raise ValueError("--checkpoint-every must be >= 1")
        if args.snapshot_every < 1:
            raise ValueError("--snapshot-every must be >= 1")
        io.check_out_folder(out)
        evo = Evolution(setup)
        if args.resume:
            state, log_rows = load_checkpoint(ckpt, evo)
        elif ckpt.exists():
            raise ValueError(f"{out} already holds an evolution; pass --resume to continue it or use another --out")
    except (ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    io.atomic_write_json(out / "setup.json", dataclasses.asdict(setup))

    steps_per_gen = evo.robot_steps_per_generation
    start = time.time()
    done_here = 0

    def report(state, dt):
        fit = np.asarray(state.fitness)
        g = int(state.generation)
        rate = steps_per_gen / dt if dt > 0 else float("nan")
        eta = (time.time() - start) / max(done_here, 1) * (setup.generations - g)
        print(f"gen {g:>4}/{setup.generations} | best F (median over runs) {np.median(fit.max(1)):.3f} "
              f"| mean F {fit.mean():.3f} | {dt:.1f} s/gen, {rate / 1e6:.1f} M robot-steps/s | about {eta:.0f} s left",
              file=sys.stderr, flush=True)

    def log(state, dt):
        fit = np.asarray(state.fitness)
        g = int(state.generation)
        unsure = evo.unsure_genomes(state.population)
        for r in range(fit.shape[0]):
            log_rows.append(dict(run=r, generation=g, best_fitness=float(fit[r].max()),
                                 mean_fitness=float(fit[r].mean()), min_fitness=float(fit[r].min()),
                                 wall_s=round(dt, 3), unsure_genomes="" if unsure is None else int(unsure[r])))
        if g % args.snapshot_every == 0:
            save_individuals(out / "snapshots" / f"best_gen{g:04d}.json", evo.best_individuals(state),
                             extra={"setup": dataclasses.asdict(setup)})

    def write_log():
        # rows resumed from a checkpoint older than the wall_s or unsure_genomes column have it empty
        io.atomic_write_csv(out / "log.csv", log_rows, fieldnames=LOG_FIELDS)

    if not args.resume:
        log_rows = []
        t0 = time.time()
        state = jax.block_until_ready(evo.init())
        done_here += 1
        dt = time.time() - t0
        log(state, dt)
        report(state, dt)
        save_checkpoint(ckpt, state, setup, log_rows)
        write_log()
    else:
        print(f"resuming at generation {int(state.generation)}/{setup.generations}", file=sys.stderr)

    while int(state.generation) < setup.generations:
        t0 = time.time()
        state = jax.block_until_ready(evo.step(state))
        done_here += 1
        dt = time.time() - t0
        log(state, dt)
        report(state, dt)
        write_log()
        if int(state.generation) % args.checkpoint_every == 0:
            save_checkpoint(ckpt, state, setup, log_rows)
    save_checkpoint(ckpt, state, setup, log_rows)
    write_log()
    best = evo.best_individuals(state)
    save_individuals(out / FILENAME, best, extra={"setup": dataclasses.asdict(setup)})
    fits = [b["fitness"] for b in best]
    print(f"done: median best fitness of the last generation {np.median(fits):.3f} "
          f"(runs: {', '.join(f'{f:.2f}' for f in fits)}); {out / FILENAME}", file=sys.stderr)
    print(json.dumps({"median_best_fitness": float(np.median(fits)), "best_fitness": fits}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
