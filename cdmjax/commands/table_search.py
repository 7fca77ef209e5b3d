"""A rule's one-flip neighbourhood: every colour-symmetric rule that differs from it on one
input and that input's mirror, benchmarked on the base rule's own settings.

    python -m experiments.table_search --mechanism hc2 --settings 300 --out docs/results/table_search

A deterministic rule is a table of its decisions on the 60 valid inputs (|Q|, White
count, g, o) (cdmjax/mechanisms/table.py). Flipping one decision and its colour mirror
gives 30 neighbours; each runs as the mechanism "table" on the benchmark's settings and
run keys of every cell (--difficulties x both colours; all variants of a cell in one
batch), so that its difference to the base rule is paired. Writes variants.csv (one row
per variant and cell: E_N, T_N, their differences to the base rule's, the exact McNemar
p of the paired exits and the Wilcoxon p of the paired consensus times), neighbourhood.md
(per variant: the worst accuracy difference over the cells, the largest T_N ratio, the
largest colour bias, and whether it meets the speed-accuracy target against the base rule: E_N
within 1 point or more, T_N at most 10 % above, colour bias at most 3 points in every
cell) and fig_neighbourhood.png/pdf (accuracy gained against time lost per difficulty).
"""

from __future__ import annotations

import cdmjax.commands  # noqa: F401  (splits the CPU host into one device per core)

import argparse
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from cdmjax.commands._flags import HelpFormatter, add_import, import_modules, renamed
from cdmjax import io, mechanisms
from cdmjax.benchmark import DOMINANTS, PAPER_DIFFICULTIES, Protocol, cell_settings
from cdmjax.config import PRESET_HELP, preset_flag, validate_difficulty
from cdmjax.mechanisms import networks
from cdmjax.mechanisms import table
from cdmjax.metrics import mcnemar_exact, summarize, wilcoxon_paired
from cdmjax.swarm.simulator import simulate

# the speed-accuracy target, against the base rule
E_TOLERANCE, T_RATIO, BIAS = 0.01, 1.10, 0.03


def _colour(c) -> str:
    return "W" if c else "B"


def describe(row, base_decision: int) -> str:
    return f"{table.input_label(row)}: {_colour(base_decision)}->{_colour(1 - base_decision)} (and mirror)"


def variants(base: str, queue_max: int, flips=None, combined: bool = False):
    """(name, packed table) of the base rule and each of its one-pair flips (only those
    of the inputs `flips`, (|Q|, White, g, o) rows, when given; with `combined` also one
    rule with all of them flipped)."""
    t0 = table.rule_table(mechanisms.get(base), queue_max)
    bits = table.unpack(t0, len(table.input_rows(queue_max)))
    rows = table.input_rows(queue_max)
    pairs = table.symmetric_pairs(queue_max)
    if flips is not None:
        chosen = []
        for row in flips:
            if tuple(row) not in rows:
                raise ValueError(f"--flips: {row} is not a valid input (|Q|, White count <= |Q|, g, o) "
                                 f"of a queue of {queue_max}")
            chosen.append(next(p for p in pairs if rows[p[0]] == tuple(row) or rows[p[1]] == tuple(row)))
        pairs = list(dict.fromkeys(chosen))
    out = [(base, t0)]
    for i, j in pairs:
        out.append((describe(rows[i], int(bits[i])), table.flip_pair(t0, (i, j), queue_max)))
    if combined and len(pairs) > 1:
        t = t0
        for pair in pairs:
            t = table.flip_pair(t, pair, queue_max)
        out.append((" + ".join(table.input_label(rows[i]) for i, _ in pairs) + " (all flipped)", t))
    return out


def parse_flips(text: str):
    """'4,1,1,1;2,0,1,1' -> [(4, 1, 1, 1), (2, 0, 1, 1)] (None for '')."""
    if not text.strip():
        return None
    try:
        return [tuple(int(v) for v in part.split(",")) for part in text.split(";") if part.strip()]
    except ValueError:
        raise ValueError(f"--flips takes inputs 'Q,white,g,o' separated by ';', got {text!r}") from None


def run(tables, protocol: Protocol, rho: float, dominant: str) -> list[dict]:
    """Every table's runs of one cell, in one batch: per table (consensus_time, exit)."""
    settings, keys = cell_settings(protocol, rho, dominant)
    k, n = len(tables), protocol.settings
    tile = lambda x: jnp.tile(x, (k,) + (1,) * (x.ndim - 1))
    params = jnp.repeat(jnp.stack(tables), n, axis=0)
    res = simulate(mechanisms.get("table"), jax.tree_util.tree_map(tile, settings), tile(keys), protocol.config,
                   protocol.params, protocol.duration, mech_params=params, early_stop=True)
    t, e = np.asarray(res.consensus_time).reshape(k, n), np.asarray(res.exit).reshape(k, n)
    out = []
    for i in range(k):  # paired with the base rule (table 0) on the same settings and keys
        s = summarize(t[i], e[i])
        s["p_exit"] = mcnemar_exact(e[i], e[0])[1]
        s["p_time"] = wilcoxon_paired(t[i], t[0])[1]
        out.append(s)
    return out


def parser() -> argparse.ArgumentParser:
    """The flags of `cdmjax table_search`."""
    ap = argparse.ArgumentParser(prog="cdmjax table_search", description=__doc__,
                                 formatter_class=HelpFormatter)
    ap.add_argument("--mechanism", default="hc2", help="the deterministic registered rule whose flips are searched "
                    "(default hc2)")
    renamed(ap, "--base", "--mechanism")
    ap.add_argument("--difficulties", default=",".join(f"{r:g}" for r in PAPER_DIFFICULTIES),
                    help="comma-separated difficulties rho*")
    ap.add_argument("--settings", type=int, default=300, help="settings per cell (default 300)")
    ap.add_argument("--duration", type=float, default=400.0, help="seconds per run")
    ap.add_argument("--seed", type=int, default=0, help="the benchmark's seed of settings and runs")
    ap.add_argument("--preset", default="paper", type=preset_flag, help="model preset: " + PRESET_HELP)
    ap.add_argument("--flips", default="", help="only the flips of these inputs, 'Q,white,g,o;...' (each with "
                    "its mirror; default: all 30)")
    ap.add_argument("--combined", action="store_true", help="with --flips: also the rule with all of them flipped")
    ap.add_argument("--dominants", default="White,Black",
                    help="colours of the cells (default both; a colour-symmetric rule's Black cell mirrors "
                         "its White one run for run)")
    ap.add_argument("--out", default="results/table_search", help="output folder (default results/table_search)")
    add_import(ap)
    return ap


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    try:
        import_modules(args.imports)
        base = mechanisms.get(args.mechanism)
        if networks.evolvable(base.name) or base.name == "table":
            raise ValueError(f"--mechanism {base.name}: a rule without parameters is needed")
        rhos = [validate_difficulty(float(x)) for x in args.difficulties.split(",") if x.strip()]
        protocol = Protocol(settings=args.settings, duration=args.duration, seed=args.seed, preset=args.preset)
        flips = parse_flips(args.flips)
        dominants = [d.strip() for d in args.dominants.split(",") if d.strip()]
        if not dominants or set(dominants) - set(DOMINANTS):
            raise ValueError(f"--dominants: one or both of {', '.join(DOMINANTS)}, got {args.dominants!r}")
        named = variants(base.name, protocol.config.queue_size, flips, args.combined)
        out = Path(args.out)
        io.check_out_folder(out)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    names, tables = [n for n, _ in named], [t for _, t in named]
    rows, t_start = [], time.time()
    for rho in rhos:
        for dom in dominants:
            t0 = time.time()
            stats = run(tables, protocol, rho, dom)
            b = stats[0]
            for name, s in zip(names, stats):
                rows.append(dict(variant=name, rho=rho, dominant=dom, E_N=s["exit_probability"],
                                 T_N=s["mean_consensus_time"], dE=s["exit_probability"] - b["exit_probability"],
                                 T_ratio=s["mean_consensus_time"] / b["mean_consensus_time"],
                                 p_exit=s["p_exit"], p_time=s["p_time"]))
            print(f"rho* {rho:g} {dom}: {len(tables)} rules x {args.settings} settings in {time.time() - t0:.0f} s",
                  file=sys.stderr, flush=True)
    io.atomic_write_csv(out / "variants.csv", rows, fieldnames=list(rows[0]))
    lines = neighbourhood_markdown(rows, names, rhos, dominants, base.name, protocol, time.time() - t_start)
    io.atomic_write_text(out / "neighbourhood.md", "\n".join(lines) + "\n")
    figure(rows, names, rhos, dominants, out / "fig_neighbourhood")
    print("\n".join(lines))
    return 0


def neighbourhood_markdown(rows, names, rhos, dominants, base, protocol, wall) -> list[str]:
    by = {(r["variant"], r["rho"], r["dominant"]): r for r in rows}
    lines = [f"# {base}'s one-flip neighbourhood", "",
             f"{len(names) - 1} colour-symmetric rules that differ from {base} on one input and its mirror, "
             f"{protocol.settings} settings per cell on {base}'s own settings and run keys (paired), "
             f"{protocol.duration:g} s, rho* {', '.join(f'{r:g}' for r in rhos)} x {' and '.join(dominants)}; "
             f"{wall:.0f} s.", "",
             f"worst dE: the lowest E_N difference to {base} over the cells (points); max T ratio: the "
             f"largest T_N / {base}'s T_N; bias: the largest |E_N White - E_N Black| (0 when one colour ran: "
             f"every variant is colour-symmetric and the Black cells mirror the White ones); target: dE >= -1 pt, "
             f"T ratio <= {T_RATIO:g} and bias <= 3 pt in every cell. Per difficulty: dE (pt) / T ratio, "
             "means of the two colours. Best gain: the cell of the largest E_N gain, with the exact McNemar "
             f"p of the paired exits against {base}'s.", "",
             "| variant | worst dE | max T ratio | bias | target | best gain (McNemar p) | "
             + " | ".join(f"rho* {r:g}" for r in rhos) + " |",
             "|---|---|---|---|---|---|" + "---|" * len(rhos)]
    order = sorted(names[1:], key=lambda n: -np.mean([by[n, r, d]["dE"] for r in rhos for d in dominants]))
    for n in [names[0]] + order:
        cells = [by[n, r, d] for r in rhos for d in dominants]
        worst = min(c["dE"] for c in cells)
        tmax = float(np.nanmax([c["T_ratio"] for c in cells]))  # NaN: a cell without any consensus
        bias = max(abs(by[n, r, "White"]["E_N"] - by[n, r, "Black"]["E_N"]) for r in rhos) \
            if len(dominants) == 2 else 0.0
        ok = worst >= -E_TOLERANCE and tmax <= T_RATIO and bias <= BIAS
        per = [f"{100 * np.mean([by[n, r, d]['dE'] for d in dominants]):+.1f} / "
               f"{np.mean([by[n, r, d]['T_ratio'] for d in dominants]):.2f}" for r in rhos]
        top = max(cells, key=lambda c: c["dE"])
        gain = f"{100 * top['dE']:+.1f} at {top['rho']:g} {top['dominant']} (p {top['p_exit']:.2g})" \
            if top["dE"] > 0 else "-"
        lines.append(f"| {n} | {100 * worst:+.1f} | {tmax:.2f} | {100 * bias:.1f} | {'yes' if ok else 'no'} | "
                     f"{gain} | " + " | ".join(per) + " |")
    return lines


def figure(rows, names, rhos, dominants, out_base) -> list[str]:
    """Accuracy gained against time lost, per difficulty: fig_neighbourhood.png/pdf/json."""
    import matplotlib.pyplot as plt

    from cdmjax.analysis.figures import save
    by = {(r["variant"], r["rho"], r["dominant"]): r for r in rows}
    fig, axes = plt.subplots(1, len(rhos), figsize=(3.2 * len(rhos), 3.2), squeeze=False)
    for ax, rho in zip(axes[0], rhos):
        x = [np.mean([by[n, rho, d]["T_ratio"] for d in dominants]) for n in names[1:]]
        y = [100 * np.mean([by[n, rho, d]["dE"] for d in dominants]) for n in names[1:]]
        ax.scatter(x, y, s=12, color="tab:blue")
        ax.scatter([1.0], [0.0], s=30, color="black", marker="x", label=names[0])
        ax.axvline(T_RATIO, color="grey", lw=0.8, ls="--")
        ax.axhline(-100 * E_TOLERANCE, color="grey", lw=0.8, ls=":")
        ax.set_title(f"rho* = {rho:g}", fontsize=9)
        ax.set_xlabel(f"T_N / {names[0]}'s")
    axes[0][0].set_ylabel(f"E_N - {names[0]}'s (points)")
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    return save(fig, out_base)


if __name__ == "__main__":
    sys.exit(main())
