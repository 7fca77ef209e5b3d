"""Evolution variants against a baseline: the networks' claims, the rules they are
measured against, and the test of each variant's counts against the baseline's.

    python -m experiments.compare_variants \\
        --variant paper=docs/results/evolution/snapshots/best_gen0200.json:docs/results/variants/paper-gen200/benchmark \\
        --variant listen-receive-only=docs/results/variants/listen-receive-only \\
        --out docs/results/variants

Each --variant is NAME=EVOLVED[:BENCHMARK]: the evolved individuals (a best_individuals.json,
a snapshot, or the evolution's folder) and the benchmark of them beside VM and MR
(default EVOLVED/benchmark); the first is the baseline. Writes variants.csv and
variants.md into --out: per variant and difficulty the networks more accurate than VM
and MR in both colours (with the benchmark's two-level 95 % interval on the rate), the
median colour bias, VM's and MR's E_N (a variant of the model moves them too), the
median best F of the evolution's last generation, and a two-sided Fisher exact test of
the count against the baseline's (the networks' successes as two binomial samples; the
settings' own noise is in the intervals, not in this test). Over the three hard
difficulties together the test is at the network level: each network's score (at how
many of rho* 0.52, 0.67, 0.82 it is more accurate than VM and MR in both colours) counted
once, a permutation test of the variant's mean score against the baseline's
(`network_level_test`), since one network's difficulties are not independent trials.

With --population-benchmark NAME=FOLDER[:REPLICATE] (the first again the baseline) it compares
population benchmarks (`cdmjax population`: every converged network of each run) at the
run level instead: per hard difficulty each run's share of converged genomes more
accurate than VM and MR in both colours (`shares.csv`; REPLICATE, say s0, keeps that
replicate's runs), the variant's mean share against the baseline's and a permutation
test over the runs (each run one value), then the runs' mean over the three difficulties
the same way; and at the network level, each distinct network of a run once
(`summary.csv`), the share of the population's distinct networks more accurate against
the baseline's by a permutation test that shuffles whole runs (`cluster_test`). Writes
populations.csv and populations.md.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import sys
from pathlib import Path

import numpy as np
from scipy import stats

from cdmjax.commands._flags import HelpFormatter
from cdmjax import io
from cdmjax.analysis.population import beats
from cdmjax.evolution.individuals import load_individuals

HARD = (0.52, 0.67, 0.82)


def parse_variant(text: str) -> tuple[str, Path, Path]:
    """(name, evolved, benchmark folder) of NAME=EVOLVED[:BENCHMARK]; ValueError otherwise."""
    name, eq, rest = text.partition("=")
    if not eq or not name or not rest:
        raise ValueError(f"--variant is NAME=EVOLVED[:BENCHMARK], got {text!r}")
    evolved, _, bench = rest.partition(":")
    evolved = Path(evolved)
    bench = Path(bench) if bench else (evolved if evolved.is_dir() else evolved.parent) / "benchmark"
    for need in (bench / "evolved_vs_rules.csv", bench / "summary.csv", bench / "evolved_replicates.csv"):
        if not need.exists():
            raise FileNotFoundError(f"variant {name}: no {need.name} in {bench} (run the benchmark with --evolved)")
    load_individuals(evolved)  # a clear error for a missing or foreign file
    return name, evolved, bench


def variant_rows(variants: list[tuple[str, Path, Path]]) -> list[dict]:
    """One row per variant and difficulty, the first variant the baseline of the tests."""
    rows = []
    for name, evolved, bench in variants:
        fitness = [float(i["fitness"]) for i in load_individuals(evolved)]
        claims = {float(r["rho"]): r for r in io.read_csv(bench / "evolved_vs_rules.csv")}
        pooled = {float(r["rho"]): r for r in io.read_csv(bench / "evolved_replicates.csv")
                  if r["claim"] == "more_accurate" and r["replicate"] in ("pooled", "all")}
        e_n = {}
        for r in io.read_csv(bench / "summary.csv"):
            if r["mechanism"] in ("vm", "mr"):
                e_n.setdefault((r["mechanism"], float(r["rho"])), []).append(float(r["exit_probability"]))
        for rho, c in sorted(claims.items()):
            p = pooled.get(rho, {})
            rows.append(dict(variant=name, rho=rho, networks=int(c["networks"]),
                             more_accurate=int(c["more_accurate_both_colours"]),
                             rate_lo=float(p["rate_lo"]) if p else float("nan"),
                             rate_hi=float(p["rate_hi"]) if p else float("nan"),
                             at_100=int(c["at_100_both_colours"]), median_colour_bias=float(c["median_colour_bias"]),
                             vm_E_N=float(np.mean(e_n[("vm", rho)])), mr_E_N=float(np.mean(e_n[("mr", rho)])),
                             median_best_F=float(np.median(fitness)),
                             settings=int(io.read_csv(bench / "summary.csv")[0]["settings"])))
    base = {r["rho"]: r for r in rows if r["variant"] == variants[0][0]}
    for r in rows:
        b = base.get(r["rho"])
        if b is None or r["variant"] == b["variant"]:
            r["p_fisher_vs_baseline"] = float("nan")
            continue
        table = [[r["more_accurate"], r["networks"] - r["more_accurate"]],
                 [b["more_accurate"], b["networks"] - b["more_accurate"]]]
        r["p_fisher_vs_baseline"] = float(stats.fisher_exact(table).pvalue)
    return rows


def network_scores(bench: Path) -> dict[str, int]:
    """{network: at how many of rho* 0.52, 0.67, 0.82 it is more accurate than VM and MR in
    both colours} from a benchmark's evolved_networks.csv and summary.csv (ties at 100 %
    counted as met, as in the benchmark's counts)."""
    best: dict = {}
    for r in io.read_csv(bench / "summary.csv"):
        if r["mechanism"] in ("vm", "mr"):
            k = (round(float(r["rho"]), 6), r["dominant"])
            best[k] = max(best.get(k, 0.0), float(r["exit_probability"]))
    met: dict = {}
    for r in io.read_csv(bench / "evolved_networks.csv"):
        rho = round(float(r["rho"]), 6)
        if not any(abs(rho - h) < 1e-9 for h in HARD):
            continue
        ok = bool(beats(float(r["E_N"]), best[rho, r["dominant"]]))
        met[r["network"], rho] = met.get((r["network"], rho), True) and ok
    scores: dict = {}
    for (net, _), ok in met.items():
        scores[net] = scores.get(net, 0) + int(ok)
    return scores


def network_level_test(a, b, draws: int = 200000, seed: int = 0) -> float:
    """Two-sided permutation p of mean(a) - mean(b), each network one value: exact over
    every split of the pooled values when there are at most `draws` of them, else from
    `draws` random splits (the observed split counted)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    pooled, n = np.concatenate([a, b]), len(a)
    observed = abs(a.mean() - b.mean())
    total = pooled.sum()
    tol = 1e-9 * max(1.0, observed)
    if math.comb(len(pooled), n) <= draws:
        sums = np.array([pooled[list(c)].sum() for c in itertools.combinations(range(len(pooled)), n)])
        diffs = np.abs(sums / n - (total - sums) / len(b))
        return float(np.mean(diffs >= observed - tol))
    rng = np.random.default_rng(seed)
    hits = 1
    for _ in range(draws):
        perm = rng.permutation(pooled)
        hits += abs(perm[:n].mean() - perm[n:].mean()) >= observed - tol
    return float(hits / (draws + 1))


def cluster_test(a, b, draws: int = 200000, seed: int = 0) -> float:
    """Two-sided permutation p of the difference in pooled proportions between two groups
    of clusters, `a` and `b` lists of (successes, trials) per cluster (a run: its
    distinct networks that succeed, of its distinct networks): whole clusters are shuffled
    between the groups, exactly over every split when there are at most `draws` of them,
    else over `draws` random splits (the observed split counted). scipy.stats.permutation_test
    shuffles single observations, not clusters of unequal size, hence this one."""
    s = np.array([c[0] for c in (*a, *b)], float)
    n = np.array([c[1] for c in (*a, *b)], float)
    k, total_s, total_n = len(a), s.sum(), n.sum()

    def gap(idx):  # |proportion of the clusters idx - that of the rest|, idx (M, k)
        sa, na = s[idx].sum(axis=-1), n[idx].sum(axis=-1)
        return np.abs(sa / na - (total_s - sa) / (total_n - na))

    observed = float(gap(np.arange(k)[None])[0])
    tol = 1e-9 * max(1.0, observed)
    if math.comb(len(s), k) <= draws:
        splits = np.array(list(itertools.combinations(range(len(s)), k)))
        return float(np.mean(gap(splits) >= observed - tol))
    rng = np.random.default_rng(seed)
    splits = np.array([rng.permutation(len(s))[:k] for _ in range(draws)])
    return float((1 + np.sum(gap(splits) >= observed - tol)) / (draws + 1))


def pooled_rows(rows: list[dict], baseline: str, scores: dict[str, dict[str, int]]) -> list[dict]:
    """Per variant, its more-accurate network-difficulties over rho* 0.52, 0.67 and 0.82
    together, its networks' mean score (`network_scores`), and the network-level
    permutation test of the scores against the baseline's (`network_level_test`)."""
    out = []
    for name in dict.fromkeys(r["variant"] for r in rows):
        hard = [r for r in rows if r["variant"] == name and any(abs(r["rho"] - h) < 1e-9 for h in HARD)]
        out.append(dict(variant=name, hits=sum(r["more_accurate"] for r in hard),
                        trials=sum(r["networks"] for r in hard), networks=len(scores[name]),
                        mean_score=float(np.mean(list(scores[name].values())))))
    base = next(o for o in out if o["variant"] == baseline)
    for o in out:
        o["p_network_level_vs_baseline"] = float("nan") if o is base else network_level_test(
            list(scores[o["variant"]].values()), list(scores[baseline].values()))
    return out


def markdown(rows: list[dict], pooled: list[dict]) -> str:
    names = list(dict.fromkeys(r["variant"] for r in rows))
    lines = ["# Evolution variants against the baseline", "",
             f"Baseline: {names[0]}. Per difficulty: networks more accurate than VM and MR in both colours, of "
             "the variant's networks [two-level 95 % interval of the rate]; median colour bias; VM's and MR's "
             "E_N (mean of the colours) in the same benchmark; Fisher's exact p of the count against the "
             "baseline's. At rho* 0.25, where VM and MR are at 97-100 %, read \"at 100 %\" (both colours), "
             "the paper's claim there.", "",
             "| variant | median best F | rho* | more accurate [95 %] | at 100 % | median bias | VM E_N | MR E_N "
             "| p vs baseline |", "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        p = "" if np.isnan(r["p_fisher_vs_baseline"]) else f"{r['p_fisher_vs_baseline']:.2f}"
        lines.append(f"| {r['variant']} | {r['median_best_F']:.2f} | {r['rho']:g} | {r['more_accurate']} / "
                     f"{r['networks']} [{r['rate_lo']:.1f}, {r['rate_hi']:.1f}] | {r['at_100']} | {100 * r['median_colour_bias']:.1f} pt "
                     f"| {100 * r['vm_E_N']:.1f} % | {100 * r['mr_E_N']:.1f} % | {p} |")
    lines += ["", "Over rho* 0.52, 0.67 and 0.82 together: network-difficulties more accurate than VM and MR, "
              "the networks' mean score (at how many of the three each is), and a permutation test of the "
              "scores against the baseline's, each network once:", "",
              "| variant | more accurate | networks | mean score | p vs baseline (network level) |",
              "|---|---|---|---|---|"]
    for o in pooled:
        p = "" if np.isnan(o["p_network_level_vs_baseline"]) else f"{o['p_network_level_vs_baseline']:.3f}"
        lines.append(f"| {o['variant']} | {o['hits']} / {o['trials']} | {o['networks']} | {o['mean_score']:.2f} | {p} |")
    return "\n".join(lines) + "\n"


def parse_population(text: str) -> tuple[str, dict, int, dict, tuple[Path, str]]:
    """(name, {rho: {run: share}}, settings per cell, {rho: {run: (networks that succeed,
    networks)}}, (folder, replicate)) of NAME=FOLDER[:REPLICATE], from the folder's
    shares.csv, summary.csv (one row per distinct network of a run) and protocol.json;
    ValueError or FileNotFoundError otherwise."""
    name, eq, rest = text.partition("=")
    if not eq or not name or not rest:
        raise ValueError(f"--population-benchmark is NAME=FOLDER[:REPLICATE], got {text!r}")
    folder, _, replicate = rest.partition(":")
    folder = Path(folder)
    for need in ("shares.csv", "summary.csv", "protocol.json"):
        if not (folder / need).exists():
            raise FileNotFoundError(f"population {name}: no {need} in {folder} (run `cdmjax population` to the end)")
    shares: dict[float, dict[str, float]] = {}
    for r in io.read_csv(folder / "shares.csv"):
        if r["level"] == "run" and (not replicate or r["name"].startswith(f"{replicate}-")):
            shares.setdefault(float(r["rho"]), {})[r["name"]] = float(r["share"])
    if not shares:
        raise ValueError(f"population {name}: no runs{' of replicate ' + replicate if replicate else ''} in "
                         f"{folder / 'shares.csv'}")
    networks: dict[float, dict[str, tuple[int, int]]] = {}
    for r in io.read_csv(folder / "summary.csv"):
        run = f"{r['replicate']}-{r['run']}"
        if run not in shares.get(HARD[0], {}):
            continue
        for rho in HARD:
            hit, n = networks.setdefault(rho, {}).get(run, (0, 0))
            networks[rho][run] = (hit + (r[f"more_accurate_{rho:g}"] == "True"), n + 1)
    settings = int(json.loads((folder / "protocol.json").read_text())["settings"])
    return name, shares, settings, networks, (folder, replicate)


SAME_SETTINGS = ("duration", "independent_colours", "preset", "seed")  # protocol fields whose settings nest


def judged_on(folder: Path, replicate: str, k: int, runs=None) -> tuple[dict, dict]:
    """(shares, networks) as `parse_population` reads them, recomputed from the folder's
    raw pieces on the first `k` settings of every cell, VM's and MR's bar too (`runs`:
    the run names to keep, default every piece's). Settings are drawn by index from the
    protocol's seed (`arena.make_settings`), so that a benchmark of k settings is the
    first k of one of more with the same protocol."""
    from cdmjax import metrics
    from cdmjax.analysis import population as pop

    found = [d for d in (folder / "raw").iterdir() if d.is_dir()] if (folder / "raw").is_dir() else []
    if len(found) != 1:
        raise ValueError(f"population {folder}: expected one protocol folder of raw pieces in {folder / 'raw'}, "
                         f"found {len(found)}")
    raw = found[0]
    with np.load(raw / "rules.npz") as z:
        bar = {(m, rho, dom): metrics.exit_probability(z[f"{m}_rho{rho:g}_{dom}_exit"][:k])
               for m in ("vm", "mr") for rho in HARD for dom in ("White", "Black")}
    shares: dict = {}
    networks: dict = {}
    for piece in sorted(raw.glob("*-run*.npz")):
        tag, run = piece.stem.split("-run")
        if replicate and tag != replicate:
            continue
        name = f"{tag}-{run}"
        if runs is not None and name not in runs:
            continue
        with np.load(piece) as z:
            copies = z["copies"]
            for rho in HARD:
                e = np.stack([np.mean(z[f"rho{rho:g}_{dom}_exit"][:, :k], axis=1) for dom in ("White", "Black")], -1)
                hits = pop.more_accurate(e, [bar["vm", rho, d] for d in ("White", "Black")],
                                         [bar["mr", rho, d] for d in ("White", "Black")])
                shares.setdefault(rho, {})[name] = float(np.sum(copies * hits) / np.sum(copies))
                networks.setdefault(rho, {})[name] = (int(hits.sum()), len(hits))
    return shares, networks


def on_common_settings(pops: list[tuple]) -> list[tuple]:
    """The populations (`parse_population`'s) judged on the settings they share with the
    baseline (the first), where their protocols nest with its (the same seed, length,
    preset, model and colour pairing): of the baseline and those, each benchmarked on
    more than the fewest, k, judged again on its first k (`judged_on`, its own runs);
    a population whose protocol does not nest is left as it is, with a warning."""
    from cdmjax.config import get_preset, same_model

    records = [json.loads((p[4][0] / "protocol.json").read_text()) for p in pops]
    key = lambda r: tuple(r.get(f) for f in SAME_SETTINGS)  # noqa: E731

    def nests(r):
        if None in key(r) or key(r) != key(records[0]):
            return False
        try:
            preset = get_preset(r["preset"])
        except (KeyError, ValueError):
            return False
        return same_model(r.get("model"), preset) and same_model(records[0].get("model"), preset)

    together = [i for i, r in enumerate(records) if nests(r)]
    for i, p in enumerate(pops):
        if i not in together:
            print(f"warning: population {p[0]}: its protocol does not nest with the baseline's; judged on its own "
                  f"{p[2]} settings", file=sys.stderr)
    if not together:
        return pops
    k = min(pops[i][2] for i in together)
    out = list(pops)
    for i in together:
        name, shares, settings, networks, (folder, replicate) = pops[i]
        if settings != k:
            shares, networks = judged_on(folder, replicate, k, runs=set(shares.get(HARD[0], {})))
        out[i] = (name, shares, k, networks, (folder, replicate))
    return out


def population_rows(pops: list[tuple]) -> list[dict]:
    """Per population and hard difficulty (then "hard", each run's mean over the three):
    its runs, mean run share (copies counted), the difference from the baseline's (the
    first) and the permutation p over runs (`network_level_test`, each run one value);
    then at the network level, each distinct network of a run once: the share of the
    population's distinct networks that succeed ("hard": their mean over the three), its
    difference from the baseline's and the permutation p with the runs as clusters
    (`cluster_test`)."""
    def per_run(shares, rho):
        if rho != "hard":
            return list(shares.get(rho, {}).values())
        runs = set.intersection(*(set(shares.get(h, {})) for h in HARD))
        return [float(np.mean([shares[h][r] for h in HARD])) for r in sorted(runs)]

    def clusters(networks, rho):  # [(successes, distinct networks)] per run
        if rho != "hard":
            return list(networks.get(rho, {}).values())
        runs = set.intersection(*(set(networks.get(h, {})) for h in HARD))
        return [(sum(networks[h][r][0] for h in HARD) / len(HARD), networks[HARD[0]][r][1]) for r in sorted(runs)]

    def share(cl):
        return sum(c[0] for c in cl) / sum(c[1] for c in cl)

    rows = []
    base_name, base, _, base_networks, _ = pops[0]
    for name, shares, settings, networks, _ in pops:
        for rho in (*HARD, "hard"):
            a, b = per_run(shares, rho), per_run(base, rho)
            ca, cb = clusters(networks, rho), clusters(base_networks, rho)
            if not a or not b or not ca or not cb:
                raise ValueError(f"population {name if not a or not ca else base_name}: no runs at rho* {rho}")
            rows.append(dict(population=name, settings=settings, rho=rho, runs=len(a), mean_share=float(np.mean(a)),
                             diff_vs_baseline=float(np.mean(a) - np.mean(b)),
                             p_vs_baseline=float("nan") if name == base_name else network_level_test(a, b),
                             networks=sum(c[1] for c in ca), network_share=share(ca),
                             network_diff_vs_baseline=share(ca) - share(cb),
                             p_network_level=float("nan") if name == base_name else cluster_test(ca, cb)))
    return rows


def population_markdown(rows: list[dict]) -> str:
    base = rows[0]["population"]
    lines = ["# Evolution variants' converged networks against the baseline's", "",
             f"Baseline: {base}. Per hard difficulty, and over the three (\"hard\": each run's mean share), the "
             "runs' mean share of converged genomes more accurate than VM and MR in both colours, its difference "
             "from the baseline's and a two-sided permutation test over the runs (each run one value); then each "
             "distinct network of a run counted once: the share of the population's distinct networks more "
             "accurate, its difference from the baseline's and a two-sided permutation test that shuffles whole "
             "runs (the runs as clusters). A run without a converged genome is not counted. Populations "
             "benchmarked on more settings than another with the same protocol are judged on the settings they "
             "share, their first (the settings column), VM's and MR's bar too.", "",
             "| population | settings | rho* | runs | mean share | minus baseline | p vs baseline | distinct networks "
             "| network share | minus baseline | p (network level) |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        p = "" if np.isnan(r["p_vs_baseline"]) else f"{r['p_vs_baseline']:.3f}"
        q = "" if np.isnan(r["p_network_level"]) else f"{r['p_network_level']:.3f}"
        rho = r["rho"] if r["rho"] == "hard" else f"{r['rho']:g}"
        lines.append(f"| {r['population']} | {r['settings']} | {rho} | {r['runs']} | {r['mean_share']:.3f} | "
                     f"{r['diff_vs_baseline']:+.3f} | {p} | {r['networks']} | {r['network_share']:.3f} | "
                     f"{r['network_diff_vs_baseline']:+.3f} | {q} |")
    return "\n".join(lines) + "\n"


def parser() -> argparse.ArgumentParser:
    """The flags of `cdmjax compare_variants`."""
    ap = argparse.ArgumentParser(prog="cdmjax compare_variants", description=__doc__,
                                 formatter_class=HelpFormatter)
    ap.add_argument("--variant", action="append", default=[], help="NAME=EVOLVED[:BENCHMARK]; the first is the baseline")
    ap.add_argument("--population-benchmark", dest="population", action="append", default=[],
                    help="NAME=FOLDER[:REPLICATE], a population benchmark's folder (cdmjax population), compared at "
                         "the run level instead; the first is the baseline")
    ap.add_argument("--out", default="results/variants", help="output folder")
    return ap


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    try:
        if args.variant and args.population:
            raise ValueError("--variant and --population-benchmark compare different things: give one of them")
        given = args.population or args.variant
        if len(given) < 2:
            raise ValueError("give a baseline and at least one variant (--variant or --population-benchmark twice or more)")
        parse = parse_population if args.population else parse_variant
        variants = [parse(v) for v in given]
        if len({v[0] for v in variants}) != len(variants):
            raise ValueError("two variants share a name")
        io.check_out_folder(Path(args.out))
        rows = population_rows(on_common_settings(variants)) if args.population else None
    except (ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.population:
        out = Path(args.out)
        io.atomic_write_csv(out / "populations.csv", rows)
        text = population_markdown(rows)
        io.atomic_write_text(out / "populations.md", text)
        print(text)
        return 0
    rows = variant_rows(variants)
    pooled = pooled_rows(rows, variants[0][0], {name: network_scores(bench) for name, _, bench in variants})
    out = Path(args.out)
    io.atomic_write_csv(out / "variants.csv", rows)
    text = markdown(rows, pooled)
    io.atomic_write_text(out / "variants.md", text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
