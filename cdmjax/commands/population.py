"""Benchmark every converged network of a set of evolutions against VM and MR.

    python -m experiments.population --evolved docs/results/evolution \\
        --evolved docs/results/evolution_seed1 --evolved docs/results/evolution_seed2 \\
        --settings 300 --out docs/results/population

Every genome of each evolution's last population at --min-fitness (default 1, the top)
is a network the run's "best individual" could have been. Genomes with the same decision
table are one network (a genome whose table is unsure, network.unsure_inputs, one of its own) (cdmjax.analysis.population), benchmarked once per run with its
copies counted, at the paper's four difficulties in both colours, in the same settings
and keys as VM and MR. The work goes in pieces: each evolutionary run's networks are
one file under --out/raw/<protocol>/ written atomically when done, so a stopped
command started again with the same flags continues where it stopped (--limit RUNS
computes that many runs' pieces and stops). When every run is done it writes:

- summary.csv: one row per distinct network of a run (replicate, run, copies, its
  table, lean and tie answers, E_N and T_N per cell, whether it is more accurate than VM
  and MR in both colours per difficulty);
- rules.csv: VM's and MR's cells;
- shares.csv and population.md: per difficulty the share of converged genomes more
  accurate than VM and MR per run, per replicate and pooled with a two-level 95 %
  interval (runs, then genomes within a run), the probability of the paper's counts
  under it (predictive, integrated over the share's uncertainty as its bootstrap gives
  it; beta-binomial and plugged-in beside it), and what predicts a network's success at
  the hard difficulties.

The share reads the paper's "best individual of the last generation" as a converged
genome drawn at random from its run. An evolution's own best_individuals.json takes the
first genome at the top fitness instead, after the first generation the elite (slot 0).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from cdmjax.commands._flags import HelpFormatter, add_import, import_modules
from cdmjax import benchmark, io, mechanisms, metrics
from cdmjax.analysis import population as pop
from cdmjax.analysis.evolved import PAPER_MORE_ACCURATE
from cdmjax.config import PRESET_HELP, model_digest, preset_flag
from cdmjax.swarm.arena import COLOURS

NETWORKS_PER_CALL = 8  # networks batched into one kernel call (one compiled shape)
HARD = (0.52, 0.67, 0.82)


@dataclasses.dataclass(frozen=True)
class ConvergedRun:
    """One evolutionary run's distinct converged networks."""

    replicate: str
    run: int
    network: str  # the mechanism the evolution's genomes decide by (its setup's network)
    genomes: np.ndarray  # (K, D) one genome per distinct table (its first in the population)
    tables: np.ndarray  # (K, 2) uint32 packed decision tables
    copies: np.ndarray  # (K,) genomes of the last population with that table
    unsure: np.ndarray  # (K,) bool: the table is unsure (that network is one genome)

    @property
    def tag(self) -> str:
        return f"{self.replicate}-run{self.run}"


def converged_runs(folder: Path, min_fitness: float, queue_max: int) -> tuple[str, list[ConvergedRun], list[int]]:
    """(replicate tag, the runs' converged networks, the runs with none) of an evolution folder."""
    from cdmjax.evolution.loop import Evolution, EvolutionSetup, load_checkpoint, saved_setup
    from cdmjax.mechanisms import networks

    path = folder / "checkpoint.npz"
    if not path.exists():
        raise FileNotFoundError(f"--evolved {folder}: no checkpoint.npz there")
    with np.load(path) as z:
        saved = saved_setup(json.loads(str(z["setup"])))
    known = {f.name for f in dataclasses.fields(EvolutionSetup)}
    setup = EvolutionSetup(**{k: v for k, v in saved.items() if k in known})
    if not networks.evolvable(setup.network):
        raise ValueError(f"--evolved {folder}: network {setup.network!r} is not an evolvable network")
    mech = mechanisms.get(setup.network)
    state, _ = load_checkpoint(path, Evolution(setup))
    fitness, population = np.asarray(state.fitness), np.asarray(state.population)
    # the table the network decides by; the paper's networks also say where it is unsure
    prepared = jax.vmap(jax.vmap(lambda g: mech.prepare(g, queue_max)))(jnp.asarray(population))
    tables = np.asarray(getattr(prepared, "table", prepared))
    unsure = np.asarray(getattr(prepared, "unsure", np.zeros(tables.shape[:2], bool)))
    runs, empty = [], []
    for r in range(fitness.shape[0]):
        idx = np.flatnonzero(fitness[r] >= min_fitness)
        if idx.size == 0:
            empty.append(r)
            continue
        order, seen, keys = [], {}, []
        for i in idx:
            # a genome whose table is unsure (network.unsure_inputs) is a network of its own:
            # its table may not be its rule ("ann" runs it as the direct network)
            key = ("genome", int(i)) if unsure[r, i] else tuple(int(w) for w in tables[r, i])
            if key not in seen:
                seen[key] = 0
                order.append(i)
                keys.append(key)
            seen[key] += 1
        runs.append(ConvergedRun(f"s{setup.seed}", r, setup.network, population[r, order], tables[r, order],
                                 np.array([seen[k] for k in keys]), unsure[r, order]))
    return f"s{setup.seed}", runs, empty


def network_cells(genomes: np.ndarray, rho: float, dominant: str, protocol: benchmark.Protocol,
                  network: str = "ann") -> dict:
    """Every network's runs in one cell: {"consensus_time", "exit"} of shape (K, settings),
    in the cell's settings and keys (benchmark.cell_settings), as benchmark.run_cell gives
    them one network at a time; NETWORKS_PER_CALL networks per kernel call (the runs of
    a network whose table is unsure of an input, `Mechanism.unsure`, again by the direct
    network: `simulate`)."""
    from cdmjax.swarm.simulator import simulate

    settings, keys = benchmark.cell_settings(protocol, rho, dominant)
    s = protocol.settings
    tile = lambda x: jnp.concatenate([x] * NETWORKS_PER_CALL)
    batch, bkeys = jax.tree_util.tree_map(tile, settings), tile(keys)
    mech = mechanisms.get(network)
    out = {"consensus_time": [], "exit": []}
    k = genomes.shape[0]
    for start in range(0, k, NETWORKS_PER_CALL):
        block = genomes[start:start + NETWORKS_PER_CALL]
        padded = np.concatenate([block, np.repeat(block[-1:], NETWORKS_PER_CALL - len(block), axis=0)])
        mp = jnp.repeat(jnp.asarray(padded, jnp.float32), s, axis=0)
        res = simulate(mech, batch, bkeys, protocol.config, protocol.params, protocol.duration, mech_params=mp,
                       early_stop=True)
        for f in out:
            out[f].append(np.asarray(getattr(res, f)).reshape(NETWORKS_PER_CALL, s)[:len(block)])
    return {f: np.concatenate(v) for f, v in out.items()}


def cell_name(rho: float, dominant: str) -> str:
    return f"rho{rho:g}_{dominant}"


def parser() -> argparse.ArgumentParser:
    """The flags of `cdmjax population`."""
    p = argparse.ArgumentParser(prog="cdmjax population", description=__doc__,
                                formatter_class=HelpFormatter,
                                epilog="Defaults are shown with each flag.")
    p.add_argument("--evolved", action="append", default=[], required=True,
                   help="an evolution's folder (its checkpoint.npz); repeat for replicates")
    p.add_argument("--min-fitness", type=float, default=1.0,
                   help="the genomes counted as converged: fitness at least this (default 1.0)")
    p.add_argument("--settings", type=int, default=300, help="settings per cell (default 300)")
    p.add_argument("--difficulties", default="0.25,0.52,0.67,0.82",
                   help="comma-separated rho* (default 0.25,0.52,0.67,0.82)")
    p.add_argument("--duration", type=float, default=400.0, help="seconds per run (default 400)")
    p.add_argument("--seed", type=int, default=0, help="benchmark seed (default 0)")
    p.add_argument("--preset", default="paper", type=preset_flag, help="model preset (default paper): " + PRESET_HELP)
    p.add_argument("--limit", type=int, default=0,
                   help="compute at most this many runs' pieces in this call, then stop (default 0: all)")
    p.add_argument("--draws", type=int, default=10000, help="bootstrap draws (default 10000)")
    p.add_argument("--out", default="results/population", help="output folder (default results/population)")
    add_import(p)
    return p


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    out = Path(args.out)
    try:
        import_modules(args.imports)
        protocol = benchmark.Protocol(settings=args.settings, duration=args.duration, seed=args.seed,
                                      preset=args.preset)
        rhos = [benchmark.validate_difficulty(float(x)) for x in args.difficulties.split(",") if x.strip()]
        if args.limit < 0:
            raise ValueError("--limit must be >= 0")
        io.check_out_folder(out)
        qmax = protocol.config.queue_size
        replicates = [converged_runs(Path(f), args.min_fitness, qmax) for f in args.evolved]
        tags = [t for t, _, _ in replicates]
        if len(set(tags)) != len(tags):
            raise ValueError(f"--evolved: two evolutions with the same seed ({', '.join(tags)})")
    except (ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    runs = [r for _, rs, _ in replicates for r in rs]
    key = (f"{protocol.preset.name}-{model_digest(protocol.preset)}_s{protocol.settings}_seed{protocol.seed}"
           f"_d{protocol.duration:g}_f{args.min_fitness:g}_rho{'-'.join(f'{r:g}' for r in rhos)}")
    raw = out / "raw" / key
    cells = [(rho, dom) for rho in rhos for dom in COLOURS]
    # the rules first (small), then the runs in a fixed shuffled order: a partial result is a random subset of runs
    rules_path = raw / "rules.npz"
    if not rules_path.exists():
        arrays = {}
        for rho, dom in cells:
            for m in ("vm", "mr"):
                res = benchmark.run_cell(mechanisms.get(m), rho, dom, protocol)
                arrays[f"{m}_{cell_name(rho, dom)}_consensus_time"] = res["consensus_time"]
                arrays[f"{m}_{cell_name(rho, dom)}_exit"] = res["exit"]
        io.atomic_write_npz(rules_path, **arrays)
    order = np.random.default_rng(0).permutation(len(runs))
    done_here, total_networks = 0, sum(len(r.copies) for r in runs)
    for i in order:
        run = runs[i]
        path = raw / f"{run.tag}.npz"
        if path.exists():
            with np.load(path) as z:  # a piece of an earlier population of this run: refused now, not at the end
                same = np.array_equal(z["tables"], run.tables) and np.array_equal(z["copies"], run.copies)
            if not same:
                print(f"error: {path} holds other networks than {run.tag}'s converged ones (the evolution changed "
                      "since): delete it to recompute", file=sys.stderr)
                return 2
            continue
        if args.limit and done_here >= args.limit:
            break
        t0 = time.time()
        arrays = {"tables": run.tables, "copies": run.copies}
        for rho, dom in cells:
            res = network_cells(run.genomes, rho, dom, protocol, run.network)
            arrays[f"{cell_name(rho, dom)}_consensus_time"] = res["consensus_time"]
            arrays[f"{cell_name(rho, dom)}_exit"] = res["exit"]
        io.atomic_write_npz(path, **arrays)
        done_here += 1
        print(f"{run.tag}: {len(run.copies)} networks ({run.copies.sum()} genomes) in {time.time() - t0:.0f} s",
              file=sys.stderr, flush=True)
    missing = [r.tag for r in runs if not (raw / f"{r.tag}.npz").exists()]
    if missing:
        print(f"{len(runs) - len(missing)} of {len(runs)} runs done ({total_networks} networks in all); "
              f"run the same command again to continue", file=sys.stderr)
        return 0
    report(out, raw, runs, replicates, cells, protocol, args)  # every piece was checked against its run above
    return 0


def _genomes(k: int) -> str:
    return f"{k} genome" if k == 1 else f"{k} genomes"


def report(out: Path, raw: Path, runs, replicates, cells, protocol, args) -> None:
    """Write summary.csv, rules.csv, shares.csv and population.md from the finished pieces."""
    with np.load(raw / "rules.npz") as z:
        rules = {k: z[k] for k in z.files}
    rule_e = {(m, rho, dom): metrics.exit_probability(rules[f"{m}_{cell_name(rho, dom)}_exit"])
              for m in ("vm", "mr") for rho, dom in cells}
    rule_rows = [dict(mechanism=m, rho=rho, dominant=dom, E_N=rule_e[m, rho, dom],
                      T_N=metrics.mean_consensus_time(rules[f"{m}_{cell_name(rho, dom)}_consensus_time"]))
                 for m in ("vm", "mr") for rho, dom in cells]
    rhos = sorted({rho for rho, _ in cells})
    rows = []
    for run in runs:
        with np.load(raw / f"{run.tag}.npz") as z:
            piece = {k: z[k] for k in z.files}
        for j in range(len(run.copies)):
            feats = pop.table_features(run.tables[j], protocol.config.queue_size)
            row = dict(replicate=run.replicate, run=run.run,
                       network=f"{int(run.tables[j][1]):08x}{int(run.tables[j][0]):08x}", copies=int(run.copies[j]),
                       table_unsure=bool(run.unsure[j]), **feats)
            for rho, dom in cells:
                row[f"E_{rho:g}_{dom}"] = metrics.exit_probability(piece[f"{cell_name(rho, dom)}_exit"][j])
                row[f"T_{rho:g}_{dom}"] = metrics.mean_consensus_time(piece[f"{cell_name(rho, dom)}_consensus_time"][j])
            for rho in rhos:
                e = np.array([row[f"E_{rho:g}_{d}"] for d in COLOURS])
                row[f"more_accurate_{rho:g}"] = bool(pop.more_accurate(
                    e, [rule_e["vm", rho, d] for d in COLOURS], [rule_e["mr", rho, d] for d in COLOURS]))
                row[f"bias_{rho:g}"] = float(e[COLOURS.index("White")] - e[COLOURS.index("Black")])  # White - Black
            rows.append(row)
    io.atomic_write_csv(out / "summary.csv", rows)
    io.atomic_write_csv(out / "rules.csv", rule_rows)
    share_rows, lines = shares(rows, rhos, args.draws)
    io.atomic_write_csv(out / "shares.csv", share_rows)
    io.atomic_write_json(out / "protocol.json", dict(protocol.record(), min_fitness=args.min_fitness,
                                                     evolved=[str(f) for f in args.evolved], draws=args.draws))
    empty = {tag: e for tag, _, e in replicates if e}
    head = ["# Every converged network against VM and MR", "",
            f"{len(rows)} distinct networks (decision tables; {_genomes(sum(r['table_unsure'] for r in rows))} "
            f"whose table is unsure counted each as its own) of {len(runs)} runs, "
            f"{sum(r['copies'] for r in rows)} genomes at fitness >= {args.min_fitness:g}; "
            f"{len({r['network'] for r in rows})} distinct tables across all runs. {protocol.settings} settings per "
            f"cell, {protocol.duration:g} s, seed {protocol.seed}, preset {protocol.preset.name}."]
    if empty:
        head.append("Runs without a converged genome, left out: " + "; ".join(
            f"{tag} run {', '.join(map(str, e))}" for tag, e in empty.items()) + ".")
    io.atomic_write_text(out / "population.md", "\n".join(head + [""] + lines) + "\n")
    print("\n".join(head + [""] + lines))


def shares(rows: list[dict], rhos: list[float], draws: int) -> tuple[list[dict], list[str]]:
    """shares.csv's rows and population.md's lines: the claim's share per run, per
    replicate and pooled, the paper's counts' probability, and its predictors."""
    run = np.array([f"{r['replicate']}-{r['run']}" for r in rows])
    replicate = np.array([r["replicate"] for r in rows])
    copies = np.array([r["copies"] for r in rows])
    out, lines = [], ["Share of converged genomes more accurate than VM and MR in both colours (ties at E_N = 100 % "
                      "count as met): per run the share of its genomes (copies counted), pooled the mean over runs "
                      "[95 % two-level bootstrap: runs, then genomes within a run]; the paper's count of ten and "
                      "the probability of at least that many under the share: predictive (integrated over the "
                      "bootstrap), beta-binomial, and with the point estimate plugged in.", "",
                      "| rho* | pooled share [95 %] | per replicate | runs at share 0 / 1 | paper | P predictive "
                      "| P beta-binomial | P plugged in |", "|---|---|---|---|---|---|---|---|"]
    for rho in rhos:
        hits = np.array([r[f"more_accurate_{rho:g}"] for r in rows], bool)
        runs, per_run = pop.run_shares(hits, copies, run)
        for name, share in zip(runs, per_run):
            out.append(dict(rho=rho, level="run", name=name, share=share))
        per_rep = {}
        for tag in sorted(set(replicate)):
            m = replicate == tag
            per_rep[tag] = float(np.mean(pop.run_shares(hits[m], copies[m], run[m])[1]))
            out.append(dict(rho=rho, level="replicate", name=tag, share=per_rep[tag]))
        boot = pop.two_level_bootstrap(hits, copies, run, draws=draws)
        pooled = float(np.mean(per_run))
        lo, hi = np.percentile(boot, [2.5, 97.5])
        k = PAPER_MORE_ACCURATE.get(rho)
        pred = bb = plug = None
        if k is not None:
            pred, bb, plug = (pop.predictive_at_least(k, 10, boot), pop.beta_binomial_at_least(k, 10, boot),
                              pop.plug_in_at_least(k, 10, pooled))
        out.append(dict(rho=rho, level="pooled", name="all", share=pooled, low=lo, high=hi, paper_count=k,
                        p_predictive=pred, p_beta_binomial=bb, p_plugged_in=plug))
        fmt = lambda v: "--" if v is None else f"{v:.3g}"
        lines.append(f"| {rho:g} | {pooled:.2f} [{lo:.2f}, {hi:.2f}] | "
                     + " / ".join(f"{v:.2f}" for v in per_rep.values())
                     + f" | {int(np.sum(per_run == 0))} / {int(np.sum(per_run == 1))} | {fmt(k)} | {fmt(pred)} "
                       f"| {fmt(bb)} | {fmt(plug)} |")
    lines += ["", "What predicts a distinct network's success (more accurate than VM and MR in both colours): the "
              "mean of each feature over the networks that succeed minus over those that do not [95 % interval, "
              "whole runs resampled]; lean: inputs leaning White minus Black; |lean|; tie_follows_ground: of the "
              "4 full-queue ties, those decided by the ground sensor.", "", "| rho* | succeed | lean | abs lean | tie_follows_ground |", "|---|---|---|---|---|"]
    for rho in [r for r in rhos if r in HARD]:
        hits = np.array([r[f"more_accurate_{rho:g}"] for r in rows], bool)
        cellsv = []
        for name in ("lean", "abs_lean", "tie_follows_ground"):
            v = np.array([abs(r["lean"]) if name == "abs_lean" else r[name] for r in rows], float)
            d, lo, hi = pop.cluster_bootstrap_difference(v, hits, run, draws=min(draws, 2000))
            cellsv.append(f"{d:+.2f} [{lo:+.2f}, {hi:+.2f}]")
            out.append(dict(rho=rho, level="predictor", name=name, share=d, low=lo, high=hi))
        lines.append(f"| {rho:g} | {int(hits.sum())} of {len(hits)} | " + " | ".join(cellsv) + " |")
    return out, lines


if __name__ == "__main__":
    sys.exit(main())
