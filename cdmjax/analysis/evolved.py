"""The paper's claims about its evolved networks, counted on benchmark runs (Sec. 5, Fig. 3).

Per network, colour and difficulty: T_N, E_N, C_N and Mann-Whitney tests of its
consensus times against MR's and VM's. Per difficulty, the counts the paper reports:
networks more accurate than both baselines in both colours (E_N above the higher of
VM's and MR's, point estimates, as the paper's figure draws the baselines' best as a
line; a network and a baseline both at 100 % count as met: population.beats), and networks faster than MR and than VM (lower mean T_N, two-sided Mann-Whitney
p < 0.05), per colour.
"""

from __future__ import annotations

import numpy as np

from cdmjax import metrics
from cdmjax.analysis import tables
from cdmjax.analysis.population import beats
from cdmjax.evolution.individuals import is_network, network_key
from cdmjax.swarm.arena import BLACK, COLOURS, WHITE

# The paper's counts (Sec. 5, ten networks); None where the paper gives no number.
PAPER_MORE_ACCURATE = {0.25: None, 0.52: 7, 0.67: 6, 0.82: 4}
PAPER_ALL_AT_100 = {0.25: 10}
PAPER_FASTER_THAN_MR = {0.25: 9, 0.52: 2, 0.67: 0, 0.82: 0}
PAPER_FASTER_THAN_VM = {0.25: 10, 0.52: None, 0.67: 8, 0.82: 7}
ALPHA = 0.05


def _faster(a_times, b_times) -> tuple[bool, float]:
    """a faster than b: lower mean T_N and Mann-Whitney p < ALPHA; (faster, p)."""
    _, p = metrics.mann_whitney(a_times, b_times)
    faster = (not np.isnan(p)) and p < ALPHA and (
        metrics.mean_consensus_time(a_times) < metrics.mean_consensus_time(b_times))
    return bool(faster), p


def network_rows(cells: dict) -> list[dict]:
    """One row per (network, rho, dominant) of cells {(mechanism, dominant, rho): runs}."""
    rows = []
    nets = sorted({k[0] for k in cells if is_network(k[0])}, key=network_key)
    rhos = sorted({k[2] for k in cells})
    for net in nets:
        for rho in rhos:
            for dom in COLOURS:
                if (net, dom, rho) not in cells:
                    continue
                x = cells[(net, dom, rho)]
                s = metrics.summarize(x["consensus_time"], x["exit"])
                row = dict(network=net, rho=rho, dominant=dom, T_N=s["mean_consensus_time"],
                           E_N=s["exit_probability"], C_N=s["consensus_fraction"])
                for base in ("mr", "vm"):
                    if (base, dom, rho) in cells:
                        faster, p = _faster(x["consensus_time"], cells[(base, dom, rho)]["consensus_time"])
                        row[f"p_vs_{base}"], row[f"faster_than_{base}"] = p, faster
                other = cells.get((net, BLACK if dom == WHITE else WHITE, rho))
                if other is not None:
                    row["colour_bias"] = abs(s["exit_probability"] - metrics.exit_probability(other["exit"]))
                rows.append(row)
    return rows


def difficulty_rows(cells: dict) -> list[dict]:
    """Per difficulty: the counts of the paper's claims, here and in the paper."""
    per = network_rows(cells)
    nets = sorted({r["network"] for r in per})
    out = []
    for rho in sorted({r["rho"] for r in per}):
        by = {(r["network"], r["dominant"]): r for r in per if r["rho"] == rho}
        best = {d: max(metrics.exit_probability(cells[(b, d, rho)]["exit"]) for b in ("vm", "mr")
                       if (b, d, rho) in cells) for d in COLOURS if any((b, d, rho) in cells for b in ("vm", "mr"))}
        both = [n for n in nets if all((n, d) in by for d in COLOURS)]
        row = dict(rho=rho, networks=len(both))
        if len(best) == 2:
            row["more_accurate_both_colours"] = sum(all(beats(by[n, d]["E_N"], best[d]) for d in COLOURS)
                                                    for n in both)
        row["at_100_both_colours"] = sum(all(by[n, d]["E_N"] == 1.0 for d in COLOURS) for n in both)
        for base in ("mr", "vm"):
            for d in COLOURS:
                row[f"faster_than_{base}_{d}"] = sum(bool(by[n, d].get(f"faster_than_{base}")) for n in both)
            row[f"faster_than_{base}_both"] = sum(
                all(by[n, d].get(f"faster_than_{base}") for d in COLOURS) for n in both)
        if "more_accurate_both_colours" in row and both:
            hits = np.array([all(beats(by[n, d]["E_N"], best[d]) for d in COLOURS) for n in both])
            row.update(count_spread(hits, PAPER_MORE_ACCURATE.get(rho)))
        row["median_colour_bias"] = float(np.median([by[n, WHITE]["colour_bias"] for n in both])) if both else np.nan
        row["paper_more_accurate"] = PAPER_MORE_ACCURATE.get(rho)
        row["paper_at_100"] = PAPER_ALL_AT_100.get(rho)
        row["paper_faster_than_mr"] = PAPER_FASTER_THAN_MR.get(rho)
        row["paper_faster_than_vm"] = PAPER_FASTER_THAN_VM.get(rho)
        out.append(row)
    return out


def count_spread(hits: np.ndarray, paper: int | None, draws: int = 20000, seed: int = 0) -> dict:
    """How much a count over ten seeds can vary: a bootstrap over the networks (95 %
    interval of the count) and, against the paper's count k of n, the binomial
    probability of a count at most ours if each network succeeded with rate k / n."""
    from scipy import stats

    n = len(hits)
    rng = np.random.default_rng(seed)
    boot = rng.choice(hits, size=(draws, n), replace=True).sum(axis=1)
    lo, hi = np.percentile(boot, [2.5, 97.5])
    out = dict(more_accurate_boot_lo=int(lo), more_accurate_boot_hi=int(hi))
    if paper is not None:
        out["p_at_most_ours_at_paper_rate"] = float(stats.binom.cdf(int(hits.sum()), n, paper / 10))
    return out


def mann_whitney_p(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Two-sided Mann-Whitney p of each row pair of a (D, n) and b (D, m), NaN entries
    dropped: scipy's asymptotic method (normal approximation with tie and continuity
    corrections), vectorised over rows, for bootstraps where scipy's row-by-row call
    dominates. NaN where a side is empty or every value is tied (no spread)."""
    from scipy import stats

    x = np.concatenate([a, b], axis=1)
    n1, n2 = (~np.isnan(a)).sum(axis=1), (~np.isnan(b)).sum(axis=1)
    n = n1 + n2
    avg = stats.rankdata(x, axis=1, nan_policy="omit")
    low = stats.rankdata(x, method="min", axis=1, nan_policy="omit")
    ties = np.nansum((2 * (avg - low) + 1) ** 2 - 1, axis=1)  # each tie group of t adds t^3 - t
    u1 = np.nansum(avg[:, :a.shape[1]], axis=1) - n1 * (n1 + 1) / 2
    u = np.maximum(u1, n1 * n2 - u1)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.sqrt(n1 * n2 / 12 * ((n + 1) - ties / (n * (n - 1))))
        p = np.clip(2 * stats.norm.sf((u - n1 * n2 / 2 - 0.5) / s), 0, 1)
    return np.where((n1 > 0) & (n2 > 0) & (s > 0), p, np.nan)


# The claims counted per network, each in both colours, and the paper's count of each.
CLAIMS = {"more_accurate": PAPER_MORE_ACCURATE, "at_100": PAPER_ALL_AT_100,
          "faster_than_mr": PAPER_FASTER_THAN_MR, "faster_than_vm": PAPER_FASTER_THAN_VM}


def claim_hits(cells: dict, rho: float, nets: list, idx: np.ndarray) -> dict:
    """Per claim of CLAIMS, a (D, networks) bool: does each network meet it, in both
    colours, on the settings idx (D, n) (indices into every cell's runs, shared by the
    mechanisms, since a cell's runs are paired by setting)? The claims' definitions are
    those of `difficulty_rows`."""
    def exits(m, d):
        return np.asarray(cells[(m, d, rho)]["exit"], float)[idx].mean(axis=-1)

    def times(m, d):
        return np.asarray(cells[(m, d, rho)]["consensus_time"], float)[idx]

    def mean_time(t):
        n = (~np.isnan(t)).sum(axis=1)
        return np.where(n > 0, np.nansum(t, axis=1) / np.maximum(n, 1), np.nan)

    base = {(m, d): (exits(m, d), times(m, d)) for m in ("vm", "mr") for d in COLOURS}
    base_mean = {k: mean_time(v[1]) for k, v in base.items()}
    out = {c: np.ones((idx.shape[0], len(nets)), bool) for c in CLAIMS}
    for j, net in enumerate(nets):
        for d in COLOURS:
            e, t = exits(net, d), times(net, d)
            out["more_accurate"][:, j] &= beats(e, np.maximum(base["vm", d][0], base["mr", d][0]))
            out["at_100"][:, j] &= e == 1.0
            for m in ("mr", "vm"):
                p = mann_whitney_p(t, base[m, d][1])
                with np.errstate(invalid="ignore"):
                    out[f"faster_than_{m}"][:, j] &= (p < ALPHA) & (mean_time(t) < base_mean[m, d])
    return out


def settings_draws(n: int, draws: int = 1000, seed: int = 0) -> np.ndarray:
    """The (draws, n) settings indices of `claims_two_level`'s bootstrap (its first draw
    from the seed, so that every group of networks shares them)."""
    return np.random.default_rng(seed).integers(0, n, (draws, n))


def claims_two_level(cells: dict, rho: float, nets=None, draws: int = 1000, seed: int = 0, hits=None) -> dict:
    """Per claim of CLAIMS, the share of networks that meet it at `rho`, with a 95 %
    interval that holds both sources of noise: each bootstrap draw resamples the
    settings (with replacement, one index set shared by every mechanism and both
    colours: a cell's runs are paired by setting, the Black cells mirror the White ones)
    and the networks (with replacement), then counts again. The Mann-Whitney tests of the
    speed claims are taken by `mann_whitney_p` in the draws and by scipy in the point
    estimate. `nets`: default every network in `cells`. `hits`: `claim_hits` of these
    networks on `settings_draws(n, draws, seed)`, when already computed (for several
    groups of one set of networks).
    Returns {claim: dict(count, rate, rate_lo, rate_hi, draws: the bootstrap's shares)}
    and networks."""
    nets = list(nets) if nets is not None else sorted({k[0] for k in cells if is_network(k[0])}, key=network_key)
    n = len(cells[("vm", WHITE, rho)]["exit"])
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, n, (draws, n))
    chosen = rng.integers(0, len(nets), (draws, len(nets)))
    boot = claim_hits(cells, rho, nets, idx) if hits is None else hits
    point = difficulty_rows({k: v for k, v in cells.items() if k[2] == rho and k[0] in nets + ["vm", "mr"]})[0]
    out: dict = {"networks": len(nets)}
    for claim in CLAIMS:
        shares = np.take_along_axis(boot[claim], chosen, axis=1).mean(axis=1)
        lo, hi = np.percentile(shares, [2.5, 97.5])
        count = point["more_accurate_both_colours" if claim == "more_accurate" else
                      "at_100_both_colours" if claim == "at_100" else f"{claim}_both"]
        out[claim] = dict(count=int(count), rate=count / len(nets), rate_lo=float(lo), rate_hi=float(hi),
                          draws=shares)
    return out


def replicate_rows(cells: dict, draws: int = 1000, seed: int = 0) -> list[dict]:
    """Per difficulty and claim (CLAIMS), per replicate (the tag of its networks' row
    names: s1 of s1-evo3) and pooled over all networks: the count and share of networks
    that meet the claim in both colours, with the two-level interval (`claims_two_level`),
    and the probability that ten networks give the paper's count exactly, and one as far
    from the expected count or further on the paper's side (at least the paper's where it
    lies above, at most where below): predictive, the binomial probability averaged over
    the two-level bootstrap's shares (the share's uncertainty integrated), with the
    plugged-in pooled share beside it (`p_paper_tail_plugged_in`), and how many networks
    would tell the pooled share from the paper's (`networks_needed`)."""
    from scipy import stats

    nets = sorted({k[0] for k in cells if is_network(k[0])}, key=network_key)
    groups: dict[str, list] = {}
    for net in nets:
        groups.setdefault(network_key(net)[0] or "all", []).append(net)
    if len(groups) > 1:
        groups["pooled"] = nets
    rows = []
    for rho in sorted({k[2] for k in cells}):
        if not all((m, d, rho) in cells for m in nets + ["vm", "mr"] for d in COLOURS):
            continue
        n = len(cells[("vm", WHITE, rho)]["exit"])
        every = claim_hits(cells, rho, nets, settings_draws(n, draws, seed))  # once for all groups
        for tag, members in groups.items():
            pos = [nets.index(m) for m in members]
            r = claims_two_level(cells, rho, members, draws, seed, hits={c: h[:, pos] for c, h in every.items()})
            for claim, paper_counts in CLAIMS.items():
                c = r[claim]
                row = dict(rho=rho, claim=claim, replicate=tag, networks=len(members), count=c["count"],
                           rate=c["rate"], rate_lo=c["rate_lo"], rate_hi=c["rate_hi"], paper_count=paper_counts.get(rho),
                           p_paper_count=None, paper_tail=None, p_paper_tail=None, p_paper_tail_plugged_in=None,
                           networks_needed=None)  # every row has every column
                paper = paper_counts.get(rho)
                if tag in ("pooled", "all") and paper is not None:
                    shares = np.clip(c["draws"], 0.0, 1.0)
                    row["p_paper_count"] = float(np.mean(stats.binom.pmf(paper, 10, shares)))
                    above = paper >= 10 * c["rate"]
                    row["paper_tail"] = ">=" if above else "<="
                    tail = (lambda p: stats.binom.sf(paper - 1, 10, p)) if above else (
                        lambda p: stats.binom.cdf(paper, 10, p))
                    row["p_paper_tail"] = float(np.mean(tail(shares)))
                    row["p_paper_tail_plugged_in"] = float(tail(c["rate"]))
                    row["networks_needed"] = networks_needed(c["rate"], paper / 10)
                rows.append(row)
    return rows


def networks_needed(rate: float, paper_rate: float, alpha: float = 0.05, power: float = 0.8,
                    most: int = 2000) -> int | None:
    """The fewest networks n at which a one-sided exact binomial test at level `alpha`
    rejects the paper's rate, when each network meets the claim at `rate`, with
    probability at least `power`; None if more than `most` are needed or the rates are
    equal."""
    from scipy import stats

    if rate == paper_rate:
        return None
    for n in range(1, most + 1):
        if rate < paper_rate:  # reject for counts at most k: the largest k with P(X <= k | paper) <= alpha
            k = int(stats.binom.ppf(alpha, n, paper_rate))
            k -= stats.binom.cdf(k, n, paper_rate) > alpha
            got = stats.binom.cdf(k, n, rate) if k >= 0 else 0.0
        else:  # reject for counts at least k
            k = int(stats.binom.isf(alpha, n, paper_rate)) + 1
            k -= stats.binom.sf(k - 2, n, paper_rate) <= alpha
            got = stats.binom.sf(k - 1, n, rate)
        if got >= power:
            return n
    return None


CLAIM_LABEL = {"more_accurate": "more accurate than VM and MR", "at_100": "at 100 %",
               "faster_than_mr": "faster than MR", "faster_than_vm": "faster than VM"}


def replicate_markdown(rows: list[dict]) -> list[str]:
    """The per-replicate tables of evolved_vs_rules.md (rows of `replicate_rows`)."""
    if not rows:
        return []
    claims = list(dict.fromkeys(r["claim"] for r in rows))
    lines = ["", "## Per replicate and pooled", "",
             "Each claim in both colours: the count of networks, their share and its 95 % two-level bootstrap "
             "interval (settings and networks resampled together; `claims_two_level`).", "",
             "| rho* | replicate | networks | " + " | ".join(CLAIM_LABEL[c] for c in claims) + " |",
             "|---|---|---|" + "---|" * len(claims)]
    by = {(r["rho"], r["replicate"], r["claim"]): r for r in rows}
    for rho, tag in dict.fromkeys((r["rho"], r["replicate"]) for r in rows):
        cells = [by[rho, tag, c] for c in claims]
        lines.append(f"| {rho:g} | {tag} | {cells[0]['networks']} | " + " | ".join(
            f"{c['count']} ({c['rate']:.2f} [{c['rate_lo']:.2f}, {c['rate_hi']:.2f}])" for c in cells) + " |")
    paper = [r for r in rows if r["p_paper_count"] is not None]
    if paper:
        lines += ["", "The probability that ten networks give the paper's count, exactly and as far from the "
                  "expected count or further on the paper's side: predictive (the binomial probability averaged "
                  "over the pooled share's two-level bootstrap, so that the share's uncertainty is counted), and "
                  "with the pooled share plugged in.", "",
                  "Networks needed: the fewest at which a one-sided exact binomial test at level 0.05 rejects "
                  "the paper's rate with power 0.8 if the pooled share is the true one.", "",
                  "| rho* | claim | pooled share | paper (of ten) | P(exactly) | P(tail) | P(tail), plugged in "
                  "| networks needed |",
                  "|---|---|---|---|---|---|---|---|"]
        for r in paper:
            need = r.get("networks_needed")
            lines.append(f"| {r['rho']:g} | {CLAIM_LABEL[r['claim']]} | {r['rate']:.2f} | {r['paper_count']} | "
                         f"{r['p_paper_count']:.3g} | {r['paper_tail']} {r['paper_count']}: {r['p_paper_tail']:.3g} | "
                         f"{r['p_paper_tail_plugged_in']:.3g} | {'--' if need is None else need} |")
    return lines


def _n(v) -> str:
    return "--" if v is None else str(v)


def markdown(cells: dict, replicates: list[dict] | None = None) -> str:
    """evolved_vs_rules.md: the per-difficulty counts against the paper's, then every
    network. `replicates`: `replicate_rows(cells)` when already computed."""
    diff = difficulty_rows(cells)
    lines = ["# Evolved networks against the voter model and the majority rule", "",
             "Counts over the networks benchmarked (paper: ten networks after 600 generations). "
             "More accurate: E_N above the higher of VM's and MR's E_N in that colour (point estimates), "
             "in both colours. Faster: lower mean T_N and two-sided Mann-Whitney p < 0.05 on the consensus "
             "times of the runs that reached a consensus (the mechanisms of a cell share its settings and "
             "run keys), per colour (White / Black; both). Colour bias: |E_N White - E_N Black|.", "",
             "| rho* | networks | more accurate than VM and MR (paper) | at 100 % in both colours (paper) "
             "| faster than MR: W / B; both (paper) | faster than VM: W / B; both (paper) | median colour bias |",
             "|---|---|---|---|---|---|---|"]
    for r in diff:
        lines.append(
            f"| {r['rho']:g} | {r['networks']} | {_n(r.get('more_accurate_both_colours'))} ({_n(r['paper_more_accurate'])}) "
            f"| {r['at_100_both_colours']} ({_n(r['paper_at_100'])}) "
            f"| {r['faster_than_mr_White']} / {r['faster_than_mr_Black']}; {r['faster_than_mr_both']} "
            f"({_n(r['paper_faster_than_mr'])}) "
            f"| {r['faster_than_vm_White']} / {r['faster_than_vm_Black']}; {r['faster_than_vm_both']} "
            f"({_n(r['paper_faster_than_vm'])}) | {100 * r['median_colour_bias']:.1f} pt |")
    lines += ["", "How far ten seeds can move the accuracy count: 95 % bootstrap interval over the networks, "
              "and P(count <= ours) if every network succeeded at the paper's rate (binomial, n = networks).", "",
              "| rho* | more accurate | bootstrap 95 % | P(<= ours) at the paper's rate |", "|---|---|---|---|"]
    for r in diff:
        if "more_accurate_boot_lo" in r:
            p = r.get("p_at_most_ours_at_paper_rate")
            lines.append(f"| {r['rho']:g} | {r['more_accurate_both_colours']} | [{r['more_accurate_boot_lo']}, "
                         f"{r['more_accurate_boot_hi']}] | {'--' if p is None else f'{p:.3g}'} |")
    lines += replicate_markdown(replicate_rows(cells) if replicates is None else replicates)
    evo = tables.evo_replicate_rows(tables.summary_rows(cells))
    if evo:
        lines += ["", "## EVO per replicate", "",
                  "Table 1's EVO row (the median over the networks, per cell) for each replicate's networks "
                  "and for all of them.", "", tables.table1_markdown(evo).rstrip()]
    lines += ["", "## Every network", "",
              "| network | rho* | dominant | T_N | E_N | C_N | p vs MR | faster than MR | p vs VM | faster than VM |",
              "|---|---|---|---|---|---|---|---|---|---|"]
    for r in network_rows(cells):
        t = "--" if np.isnan(r["T_N"]) else f"{r['T_N']:.1f} s"
        lines.append(f"| {r['network']} | {r['rho']:g} | {r['dominant']} | {t} | {100 * r['E_N']:.1f} % "
                     f"| {100 * r['C_N']:.1f} % | {r.get('p_vs_mr', np.nan):.2g} | {'yes' if r.get('faster_than_mr') else 'no'} "
                     f"| {r.get('p_vs_vm', np.nan):.2g} | {'yes' if r.get('faster_than_vm') else 'no'} |")
    return "\n".join(lines) + "\n"


def cells_from_runs(rows: list[dict]) -> dict:
    """{(mechanism, dominant, rho): {consensus_time, exit}} from runs.csv(.gz) rows."""
    cells: dict = {}
    for r in rows:
        key = (r["mechanism"], r["dominant"], float(r["rho"]))
        c = cells.setdefault(key, {"consensus_time": [], "exit": []})
        c["consensus_time"].append(float(r["consensus_time"]))
        c["exit"].append(bool(int(r["exit"])))
    return {k: {m: np.asarray(v) for m, v in c.items()} for k, c in cells.items()}


def bias_vs_asymmetry(cells: dict, symmetry_rows: list[dict]) -> tuple[list[dict], list[dict]]:
    """Does a network's colour asymmetry on the valid inputs predict its colour bias?

    Per network: lean = (inputs leaning White) - (leaning Black) from symmetry.csv, and
    per difficulty the signed bias E_N White - E_N Black. Returns (per-network rows,
    per-difficulty Spearman correlations of lean with the signed bias)."""
    from scipy import stats

    lean = {r["network"]: int(r["lean_white"]) - int(r["lean_black"]) for r in symmetry_rows}
    per = {(r["network"], r["rho"], r["dominant"]): r for r in network_rows(cells)}
    rhos = sorted({k[1] for k in per})
    rows, corr = [], []
    for net in sorted(lean, key=network_key):
        row = dict(network=net, lean=lean[net])
        for rho in rhos:
            if (net, rho, WHITE) in per and (net, rho, BLACK) in per:
                row[f"signed_bias_{rho:g}"] = per[net, rho, WHITE]["E_N"] - per[net, rho, BLACK]["E_N"]
        rows.append(row)
    for rho in rhos:
        pairs = [(r["lean"], r[f"signed_bias_{rho:g}"]) for r in rows if f"signed_bias_{rho:g}" in r]
        if len(pairs) >= 3 and len({a for a, _ in pairs}) > 1 and len({b for _, b in pairs}) > 1:
            res = stats.spearmanr([a for a, _ in pairs], [b for _, b in pairs])
            corr.append(dict(rho=rho, networks=len(pairs), spearman=float(res.statistic), p=float(res.pvalue)))
        else:
            corr.append(dict(rho=rho, networks=len(pairs), spearman=float("nan"), p=float("nan")))
    return rows, corr


def bias_markdown(rows: list[dict], corr: list[dict]) -> str:
    rhos = [c["rho"] for c in corr]
    lines = ["# Colour asymmetry of the decision function against the measured colour bias", "",
             "lean: valid inputs with a non-empty queue whose decision is White for both the input and its "
             "colour mirror, minus those Black for both (symmetry.csv); signed bias: E_N White - E_N Black.", "",
             "| network | lean | " + " | ".join(f"signed bias rho*={r:g}" for r in rhos) + " |",
             "|---|---|" + "---|" * len(rhos)]
    for r in rows:
        lines.append(f"| {r['network']} | {r['lean']:+d} | " + " | ".join(
            f"{100 * r[f'signed_bias_{rho:g}']:+.1f} pt" if f"signed_bias_{rho:g}" in r else "--" for rho in rhos) + " |")
    lines += ["", "| rho* | networks | Spearman (lean, signed bias) | p |", "|---|---|---|---|"]
    for c in corr:
        lines.append(f"| {c['rho']:g} | {c['networks']} | {c['spearman']:.2f} | {c['p']:.2g} |")
    return "\n".join(lines) + "\n"
