"""Explain evolved decision networks: SHAP over every valid input (Fig. 4), input distributions (Fig. 5).

    python -m experiments.analyze --evolved results/evolution --out results/analysis

--evolved may be given several times (replicates of an evolution): the networks are
then named by replicate (s1-evo3, as the benchmark names them) and approaches.md counts
them per replicate and over all.

Writes shap.csv (network, feature, mean_abs_shap; features w+l, g, o: the paper's
grouping, shap's exact values of w and l summed), shap_values.csv (every input
combination), shap3.csv and shap3_values.csv (the same with (w, l) as one player: exact
3-player Shapley values), approaches.md (each network's top group and margin, counted
by argmax as the paper does and with close calls marked undecided, both ways), inputs.csv
(w, l, g, o at the decisions of all robots in one 200 s run at rho* = 0.25, Black and
White dominant), symmetry.csv (the non-empty-queue inputs whose decision is not
colour-mirrored, leaning White or Black; inputs as (w, l, g, o)), evaluations.csv/.md (each network re-simulated in the environments of
its last evaluation, when the file stores the evolution setup) and fig4 (paper grouping), fig4_players (3 players) and fig5 as PNG and PDF.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import jax
import numpy as np

from cdmjax.commands._flags import HelpFormatter, add_import, import_modules, renamed
from cdmjax import io, mechanisms
from cdmjax.swarm import arena, simulator
from cdmjax.analysis import figures, shap_analysis
from cdmjax.config import PRESET_HELP, preset_flag, get_preset
from cdmjax.evolution.individuals import load_individuals, network_key, network_name, network_of, replicate_tags
from cdmjax.swarm.arena import COLOURS


def decision_inputs(genome, rho: float, duration: float, seed: int, preset: str, network: str = "ann") -> list[dict]:
    """inputs.csv rows of one network: value counts of w, l, g, o at every decision of one run."""
    p = get_preset(preset)
    rows = []
    for dom in COLOURS[::-1]:
        s = arena.make_settings(jax.random.PRNGKey(seed), 1, rho, p.config, p.params, dom)
        trace, _ = simulator.trajectory(mechanisms.get(network), jax.tree_util.tree_map(lambda x: x[0], s),
                                        jax.random.PRNGKey(seed + 1), p.config, p.params, duration,
                                        mech_params=np.asarray(genome, np.float32))
        hist = shap_analysis.input_histogram(trace.decided, trace.inputs)
        for f, counts in hist.items():
            for v, c in counts.items():
                rows.append(dict(dominant=dom, feature=f, value=v, count=c))
    return rows


def evaluation_rows(path, replicate: str = "") -> list[dict]:
    """Each best network in the environments of its last evaluation (the paper's "six
    evaluations"), re-simulated from the evolution setup stored with the individuals;
    [] when the file has no setup. ValueError if a re-simulated fitness differs."""
    from cdmjax.evolution.individuals import FILENAME
    from cdmjax.evolution.fitness import swarm_fitness
    from cdmjax.evolution.loop import Evolution, EvolutionSetup, saved_setup

    path = Path(path)
    doc = json.loads((path / FILENAME if path.is_dir() else path).read_text())
    if "setup" not in doc:
        return []
    inds = doc["individuals"]
    evo = Evolution(EvolutionSetup(**saved_setup(doc["setup"])))
    rows = []
    for gen in sorted({i["generation"] for i in inds}):
        group = [i for i in inds if i["generation"] == gen]
        genomes = np.zeros((evo.setup.runs, len(group[0]["genome"])), np.float32)
        for i in group:
            genomes[i["run"]] = i["genome"]
        res = evo.evaluation_runs(genomes, gen)
        for i in group:
            r = i["run"]
            f = float(swarm_fitness(res.late_correct_fraction[r], evo.setup.fitness))
            if not np.isclose(f, i["fitness"], atol=1e-6):
                raise ValueError(f"run {r}: re-simulated fitness {f} differs from the stored {i['fitness']}")
            t = res.consensus_time[r]
            rows.append(dict(network=network_name(r, replicate), generation=gen, fitness=f, evaluations=len(t),
                             T_N=float(np.nanmean(t)) if np.any(~np.isnan(t)) else float("nan"),
                             E_N=float(np.mean(res.exit[r])), C_N=float(np.mean(~np.isnan(t)))))
    return rows


def evaluations_markdown(rows: list[dict]) -> list[str]:
    t = np.array([r["T_N"] for r in rows])
    lines = ["# The best networks in their last evaluations", "",
             "T_N and E_N over each network's evaluations in the generation it was picked from "
             "(the paper: all ten at E_N = 100 %, T_N within [51.2 s, 71.0 s], median 54.1 s).", "",
             f"- E_N = 100 %: {sum(r['E_N'] == 1.0 for r in rows)} of {len(rows)}",
             f"- T_N within [{np.nanmin(t):.1f} s, {np.nanmax(t):.1f} s], median {np.nanmedian(t):.1f} s", "",
             "| network | generation | F | T_N | E_N |", "|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['network']} | {r['generation']} | {r['fitness']:.3f} | {r['T_N']:.1f} s "
                     f"| {100 * r['E_N']:.0f} % |")
    return lines


def approaches_markdown(importances: dict, importances3: dict) -> list[str]:
    """approaches.md: per network the top group and its margin, then the counts, both ways."""
    m = shap_analysis.UNDECIDED_MARGIN
    lines = ["# Highest-impact feature group per network", "",
             "Margin: (top - second) / top of the mean |SHAP| per group; a network with a margin "
             f"below {m:.0%} is marked undecided in the second count.", "",
             "| network | paper grouping: top | margin | (w, l) one player: top | margin |", "|---|---|---|---|---|"]
    for net in importances:
        a, b = importances[net], importances3[net]
        lines.append(f"| {net} | {max(a, key=a.get)} | {shap_analysis.margin(a):.1%} "
                     f"| {max(b, key=b.get)} | {shap_analysis.margin(b):.1%} |")
    for title, imp in (("Paper grouping (w and l separate players, their values summed)", importances),
                       ("(w, l) as one player (exact 3-player Shapley values)", importances3)):
        by_argmax, decided = shap_analysis.approach_counts(imp)
        lines += ["", f"## {title}", ""]
        for g, nets in by_argmax.items():
            lines.append(f"- {shap_analysis.APPROACH[g]}: {len(nets)} of {len(imp)}"
                         + (f" ({', '.join(nets)})" if nets else ""))
        lines.append(f"- with a margin of {m:.0%}: "
                     + ", ".join(f"{g} {len(decided[g])}" for g in shap_analysis.GROUPS)
                     + f", undecided {len(decided['undecided'])}"
                     + (f" ({', '.join(decided['undecided'])})" if decided["undecided"] else ""))
    tags = sorted({network_key(n)[0] for n in importances})
    if len(tags) > 1:
        lines += ["", "## Per replicate and over all (paper grouping)", "",
                  "| replicate | networks | w+l first | g first | o first | undecided (margin) |", "|---|---|---|---|---|---|"]
        for tag in tags + [None]:
            imp = {n: v for n, v in importances.items() if tag is None or network_key(n)[0] == tag}
            by_argmax, decided = shap_analysis.approach_counts(imp)
            lines.append(f"| {tag or 'all'} | {len(imp)} | " + " | ".join(str(len(by_argmax[g])) for g in shap_analysis.GROUPS)
                         + f" | {len(decided['undecided'])} |")
    pr = shap_analysis.paper_approaches_probability(importances)
    paper = " / ".join(str(shap_analysis.PAPER_APPROACHES[g]) for g in shap_analysis.GROUPS)
    lines += ["", f"The paper's ten networks: {paper} (w+l / g / o first). Under the shares first here "
              + "(" + ", ".join(f"{g} {v:.2f}" for g, v in pr["shares"].items()) + "), ten networks give "
              f"exactly the paper's counts with probability {pr['pmf']:.3g}; counts no more likely than the "
              f"paper's have probability {pr['p']:.3g} (exact multinomial test)."]
    return lines


def parser() -> argparse.ArgumentParser:
    """The flags of `cdmjax analyze`."""
    ap = argparse.ArgumentParser(prog="cdmjax analyze", description=__doc__,
                                 formatter_class=HelpFormatter)
    ap.add_argument("--evolved", action="append", required=True,
                    help="best_individuals.json or the folder holding it; repeat for several evolutions")
    ap.add_argument("--out", default="results/analysis", help="output folder")
    ap.add_argument("--difficulty", type=float, default=0.25, help="difficulty rho* of the input-distribution run (default 0.25)")
    renamed(ap, "--rho", "--difficulty", type=float)
    ap.add_argument("--duration", type=float, default=200.0, help="seconds of the input-distribution run")
    ap.add_argument("--seed", type=int, default=0, help="seed of the input-distribution run")
    ap.add_argument("--preset", default="paper", type=preset_flag, help="model preset: " + PRESET_HELP)
    add_import(ap)
    return ap


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    try:
        import_modules(args.imports)
        sources = [(tag, path, load_individuals(path), network_of(path))
                   for path, tag in zip(args.evolved, replicate_tags(args.evolved))]
        io.check_out_folder(args.out)
    except (FileNotFoundError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    out = Path(args.out)
    shap_rows, value_rows, input_rows, importances = [], [], [], {}
    shap3_rows, value3_rows, importances3, symmetry_rows = [], [], {}, []
    for tag, _, individuals, network in sources:
        for ind in individuals:
            net = network_name(ind["run"], tag)
            res = shap_analysis.explain_network(ind["genome"], network)
            importances[net] = res["importance"]
            for feat, v in res["importance"].items():
                shap_rows.append(dict(network=net, feature=feat, mean_abs_shap=v))
            for x, sv in zip(res["data"], res["values"]):
                value_rows.append(dict(network=net, w=x[0], l=x[1], g=x[2], o=x[3], shap_w=sv[0], shap_l=sv[1],
                                       shap_g=sv[2], shap_o=sv[3], base_value=res["base_value"]))
            asym = shap_analysis.colour_asymmetry(shap_analysis.network_model(ind["genome"], network))
            fmt = lambda xs: " ".join(f"({x[0]:.2f},{x[1]:.2f},{x[2]:.0f},{x[3]:.0f})" for x in xs)  # noqa: E731
            symmetry_rows.append(dict(network=net, inputs=asym["inputs"], lean_white=asym["lean_white"],
                                      lean_black=asym["lean_black"], white_inputs=fmt(asym["white_inputs"]),
                                      black_inputs=fmt(asym["black_inputs"])))
            importances3[net] = res["importance3"]
            for feat, v in res["importance3"].items():
                shap3_rows.append(dict(network=net, feature=feat, mean_abs_shap=v))
            for x, sv in zip(res["data"], res["values3"]):
                value3_rows.append(dict(network=net, w=x[0], l=x[1], g=x[2], o=x[3], shap_wl=sv[0], shap_g=sv[1],
                                        shap_o=sv[2], base_value=res["base_value3"]))
            for r in decision_inputs(ind["genome"], args.difficulty, args.duration, args.seed, args.preset, network):
                input_rows.append(dict(network=net, **r))
            print(f"{net}: mean |SHAP| " + ", ".join(f"{k} {v:.3f}" for k, v in res["importance"].items())
                  + f" -> {res['top']}; (w, l) as one player: "
                  + ", ".join(f"{k} {v:.3f}" for k, v in res["importance3"].items()) + f" -> {res['top3']}",
                  file=sys.stderr)
    lines = approaches_markdown(importances, importances3)
    io.atomic_write_csv(out / "shap.csv", shap_rows)
    io.atomic_write_csv(out / "shap_values.csv", value_rows)
    io.atomic_write_csv(out / "shap3.csv", shap3_rows)
    io.atomic_write_csv(out / "shap3_values.csv", value3_rows)
    io.atomic_write_csv(out / "symmetry.csv", symmetry_rows)
    io.atomic_write_csv(out / "inputs.csv", input_rows)
    io.atomic_write_text(out / "approaches.md", "\n".join(lines) + "\n")
    try:
        evals = [r for tag, path, _, _ in sources for r in evaluation_rows(path, tag)]
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if evals:
        io.atomic_write_csv(out / "evaluations.csv", evals)
        io.atomic_write_text(out / "evaluations.md", "\n".join(evaluations_markdown(evals)) + "\n")
        print("\n".join(evaluations_markdown(evals)[4:6]), file=sys.stderr)
    figures.fig4(shap_rows, out / "fig4")
    figures.fig4(shap3_rows, out / "fig4_players", title="mean |SHAP|, (w, l) as one player")
    figures.fig5(input_rows, out / "fig5")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
