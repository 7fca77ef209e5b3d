"""Table 1 of the paper from summary rows (Markdown, LaTeX)."""

from __future__ import annotations

import math

import numpy as np

from cdmjax import metrics
from cdmjax.evolution.individuals import EVO, is_network, network_key
from cdmjax.swarm.arena import COLOURS

ORDER = ["vm", "mr", EVO, "hc1", "hc2", "hc3", "hc3_evo2", "dc"]
LABEL = {"vm": "VM", "mr": "MR", "hc1": "HC1", "hc2": "HC2", "hc3": "HC3", "hc3_evo2": "HC3 (evo2)", EVO: "EVO",
         "dc": "DC"}


def _mech_order(mechs):
    known = [m for m in ORDER if m in mechs]
    return known + [m for m in mechs if m not in known and not is_network(m)]


def index_rows(rows) -> dict:
    """Summary rows by (mechanism, dominant, rho)."""
    return {(r["mechanism"], r["dominant"], float(r["rho"])): r for r in rows}


def _median_rows(rows: list[dict], name: str) -> list[dict]:
    """Rows `name` per (dominant, rho): the median over the networks' rows among `rows`."""
    out = []
    for rho in sorted({r["rho"] for r in rows}):
        for dom in COLOURS:
            ind = [r for r in rows if is_network(r["mechanism"]) and r["dominant"] == dom and r["rho"] == rho]
            if ind:
                med = lambda f, agg=np.nanmedian: float(agg([float(r[f]) for r in ind]))  # noqa: E731
                out.append(dict(mechanism=name, dominant=dom, rho=rho, settings=ind[0]["settings"],
                                mean_consensus_time=med("mean_consensus_time"),
                                exit_probability=med("exit_probability", np.median),
                                consensus_fraction=med("consensus_fraction", np.median),
                                median_consensus_time=med("median_consensus_time"),
                                std_consensus_time=float("nan")))
    return out


def summary_rows(results: dict) -> list[dict]:
    """summary.csv rows of cells {(mechanism, dominant, rho): runs}, plus EVO rows (the
    median over the evolved networks' rows, as the paper reports EVO) when present."""
    rows = [dict(mechanism=name, dominant=dom, rho=rho, **metrics.summarize(res["consensus_time"], res["exit"]))
            for (name, dom, rho), res in results.items()]
    return rows + _median_rows(rows, EVO)


def evo_replicate_rows(rows: list[dict]) -> list[dict]:
    """EVO's rows per replicate (`EVO s1`: the median over the networks named s1-evo*) and
    over all networks, from summary rows; [] unless the networks come from several
    replicates."""
    nets = [r for r in rows if is_network(r["mechanism"])]
    tags = sorted({network_key(r["mechanism"])[0] for r in nets})
    if len(tags) < 2:
        return []
    out = []
    for tag in tags:
        out += _median_rows([r for r in nets if network_key(r["mechanism"])[0] == tag], f"{EVO} {tag}")
    return out + _median_rows(nets, EVO)


def _cell(r, latex=False):
    """(T_N, E_N, C_N) of one summary row; C_N is the fraction of runs behind T_N."""
    if r is None:
        return ("--", "--", "--")
    t = float(r["mean_consensus_time"])
    e = 100 * float(r["exit_probability"])
    c = 100 * float(r["consensus_fraction"])
    ts = "--" if math.isnan(t) else f"{t:.1f} s"
    es, cs = f"{e:.1f} %", f"{c:.1f} %"
    if latex:
        ts = ts.replace(" s", "~s")
        es, cs = es.replace(" %", "~\\%"), cs.replace(" %", "~\\%")
    return ts, es, cs


NOTE = ("T_N: mean consensus time over the runs that reached a consensus (right or wrong) within "
        "the run; C_N: the fraction of runs that did (the rest are censored, not in T_N); E_N: "
        "the fraction of runs in which all robots held the dominant colour at some time.")


def table1_markdown(rows: list[dict]) -> str:
    """Markdown table: rows (dominant, mechanism), columns T_N and E_N per rho*."""
    idx = index_rows(rows)
    rhos = sorted({float(r["rho"]) for r in rows})
    mechs = _mech_order(list(dict.fromkeys(r["mechanism"] for r in rows)))
    head = "| dominant | mechanism | " + " | ".join(
        f"T_N (rho*={r:g}) | E_N (rho*={r:g}) | C_N (rho*={r:g})" for r in rhos) + " |"
    sep = "|" + "---|" * (2 + 3 * len(rhos))
    lines = [head, sep]
    for dom in COLOURS[::-1]:
        for m in mechs:
            cells = [c for rho in rhos for c in _cell(idx.get((m, dom, rho)))]
            lines.append(f"| {dom} | {LABEL.get(m, m)} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n\n" + NOTE + "\n"


def table1_latex(rows: list[dict]) -> str:
    """LaTeX tabular in the layout of the paper's Table 1."""
    idx = index_rows(rows)
    rhos = sorted({float(r["rho"]) for r in rows})
    mechs = _mech_order(list(dict.fromkeys(r["mechanism"] for r in rows)))
    cols = "rr" + "rrr" * len(rhos)
    out = [f"% {NOTE}", f"\\begin{{tabular}}{{{cols}}}", "\\hline",
           "dominant & mechanism & " + " & ".join(f"\\multicolumn{{3}}{{c}}{{$\\rho^*={r:g}$}}" for r in rhos) + " \\\\",
           " & & " + " & ".join("$\\overline{T}_N$ & $E_N$ & $C_N$" for _ in rhos) + " \\\\", "\\hline"]
    for dom in COLOURS[::-1]:
        for i, m in enumerate(mechs):
            cells = [c for rho in rhos for c in _cell(idx.get((m, dom, rho)), latex=True)]
            lead = f"\\textit{{{dom}}}" if i == 0 else ""
            out.append(f"{lead} & {LABEL.get(m, m)} & " + " & ".join(cells) + " \\\\")
        out.append("\\hline")
    out.append("\\end{tabular}")
    return "\n".join(out) + "\n"
