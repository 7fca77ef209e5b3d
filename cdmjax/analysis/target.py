"""The speed-accuracy target for a rule or an evolved network, measured against HC2.

The target, its one definition (the front's `front.target_rows` and this module's
`network_summary` both apply it): in both colours at every difficulty E_N at least HC2's
minus 1 point (point estimates); at rho* 0.67 and 0.82 in both colours E_N above HC2's and
significantly so (exact McNemar on the paired exits, Holm-adjusted over those four
cells, p < 0.05); mean T_N at most 1.10 x HC2's in every cell; a colour bias |E_N White -
E_N Black| of at most 3 points at every difficulty. The cells of one (rho*, colour) share
their settings and run keys, so the tests are paired: exact McNemar on the exits,
Wilcoxon signed-rank on the consensus times of the runs where both reached a consensus.
"""

from __future__ import annotations


import numpy as np

from cdmjax import metrics
from cdmjax.evolution.individuals import is_network, network_key
from cdmjax.swarm.arena import BLACK, COLOURS, WHITE

E_MARGIN, T_RATIO, BIAS_MAX, HARD, ALPHA = 0.01, 1.10, 0.03, (0.67, 0.82), 0.05
REFERENCE = "hc2"


def holm(p) -> np.ndarray:
    """Holm's step-down adjusted p-values (NaN entries kept NaN and not counted).

    scipy offers only Benjamini-Hochberg (false_discovery_control); Holm controls the
    family-wise error, which a claim that one rule beats another needs."""
    p = np.asarray(p, float)
    out = np.full(p.shape, np.nan)
    ok = np.flatnonzero(~np.isnan(p))
    order = ok[np.argsort(p[ok], kind="stable")]
    m = len(order)
    running = 0.0
    for i, j in enumerate(order):
        running = max(running, min(1.0, (m - i) * p[j]))
        out[j] = running
    return out


def significantly_above_on_hard(cells: list[dict], alpha: float = ALPHA) -> bool:
    """Whether a rule's rows (rho, E_N_diff, p_exit_mcnemar per cell) are above the
    reference and significantly so, Holm-adjusted, in every hard cell (both colours at
    rho* 0.67 and 0.82)."""
    hard = [r for r in cells if any(abs(float(r["rho"]) - h) < 1e-9 for h in HARD)]
    if len(hard) != 2 * len(HARD):
        return False
    adj = holm([r["p_exit_mcnemar"] for r in hard])
    return bool(all(r["E_N_diff"] > 0 and p < alpha for r, p in zip(hard, adj)))


def rows(cells: dict, reference: str = REFERENCE) -> list[dict]:
    """One row per (network, rho, dominant) of cells {(mechanism, dominant, rho): runs}
    that has a `reference` cell beside it."""
    out = []
    nets = sorted({k[0] for k in cells if is_network(k[0])}, key=network_key)
    for net in nets:
        for rho in sorted({k[2] for k in cells if k[0] == net}):
            for dom in COLOURS:
                x, ref = cells.get((net, dom, rho)), cells.get((reference, dom, rho))
                if x is None or ref is None:
                    continue
                other = cells.get((net, BLACK if dom == WHITE else WHITE, rho))
                e, e_ref = metrics.exit_probability(x["exit"]), metrics.exit_probability(ref["exit"])
                t, t_ref = metrics.mean_consensus_time(x["consensus_time"]), metrics.mean_consensus_time(
                    ref["consensus_time"])
                _, p_e = metrics.mcnemar_exact(x["exit"], ref["exit"])
                _, p_t, pairs = metrics.wilcoxon_paired(x["consensus_time"], ref["consensus_time"])
                bias = abs(e - metrics.exit_probability(other["exit"])) if other is not None else float("nan")
                out.append(dict(network=net, rho=rho, dominant=dom, E_N=e, E_N_ref=e_ref, E_N_diff=e - e_ref,
                                p_exit_mcnemar=p_e, T_N=t, T_N_ref=t_ref, T_N_ratio=t / t_ref,
                                p_time_wilcoxon=p_t, time_pairs=pairs, colour_bias=bias,
                                accurate_enough=bool(e >= e_ref - E_MARGIN), fast_enough=bool(t <= T_RATIO * t_ref),
                                unbiased_enough=bool(bias <= BIAS_MAX)))
    return out


def network_summary(target_rows: list[dict]) -> list[dict]:
    """Per network: how many of its cells meet each part of the target, and how far it
    is from it (the largest E_N shortfall against HC2, the largest T_N ratio, the
    largest colour bias)."""
    out = []
    for net in dict.fromkeys(r["network"] for r in target_rows):
        rs = [r for r in target_rows if r["network"] == net]
        out.append(dict(network=net, cells=len(rs), accurate_cells=sum(r["accurate_enough"] for r in rs),
                        fast_cells=sum(r["fast_enough"] for r in rs),
                        unbiased_difficulties=len({r["rho"] for r in rs if r["unbiased_enough"]}),
                        difficulties=len({r["rho"] for r in rs}),
                        worst_E_N_shortfall=float(max(0.0, -min(r["E_N_diff"] for r in rs))),
                        worst_T_N_ratio=float(max(r["T_N_ratio"] for r in rs)),
                        worst_colour_bias=float(max(r["colour_bias"] for r in rs)),
                        significantly_above_on_hard=significantly_above_on_hard(rs),
                        met=all(r["accurate_enough"] and r["fast_enough"] and r["unbiased_enough"] for r in rs)
                        and significantly_above_on_hard(rs)))
    return out


def markdown(target_rows: list[dict], reference: str = REFERENCE) -> str:
    """target.md: the per-network summary, then every cell with its paired tests."""
    summary = network_summary(target_rows)
    ref = reference.upper()
    lines = [f"# Evolved networks against the speed-accuracy target ({ref})", "",
             f"Target, in both colours at every difficulty: E_N >= {ref}'s - {100 * E_MARGIN:g} point, mean T_N <= "
             f"{T_RATIO:g} x {ref}'s, colour bias |E_N White - E_N Black| <= {100 * BIAS_MAX:g} points (point "
             f"estimates); and at rho* {' and '.join(f'{h:g}' for h in HARD)} E_N above {ref}'s in both colours, "
             f"significantly (exact McNemar, Holm-adjusted over those cells, p < {ALPHA:g}). Paired tests on the "
             f"shared settings: exact McNemar (exits), Wilcoxon signed-rank (consensus times where both reached "
             f"one).", "",
             "| network | cells accurate enough | cells fast enough | difficulties unbiased enough | "
             f"significantly above {ref} on the hard cells | largest E_N shortfall | largest T_N ratio | "
             "largest colour bias | target met |",
             "|---|---|---|---|---|---|---|---|---|"]
    for s in sorted(summary, key=lambda s: (not s["met"], -(s["accurate_cells"] + s["fast_cells"]),
                                            s["worst_E_N_shortfall"])):
        lines.append(f"| {s['network']} | {s['accurate_cells']} / {s['cells']} | {s['fast_cells']} / {s['cells']} | "
                     f"{s['unbiased_difficulties']} / {s['difficulties']} | "
                     f"{'yes' if s['significantly_above_on_hard'] else 'no'} | {100 * s['worst_E_N_shortfall']:.1f} pt | "
                     f"{s['worst_T_N_ratio']:.2f} | {100 * s['worst_colour_bias']:.1f} pt | "
                     f"{'yes' if s['met'] else 'no'} |")
    lines += ["", "| network | rho* | dominant | E_N | E_N " + ref + " | McNemar p | T_N | T_N " + ref +
              " | ratio | Wilcoxon p | colour bias |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in target_rows:
        lines.append(f"| {r['network']} | {r['rho']:g} | {r['dominant']} | {100 * r['E_N']:.1f} % | "
                     f"{100 * r['E_N_ref']:.1f} % | {r['p_exit_mcnemar']:.2g} | {r['T_N']:.1f} s | "
                     f"{r['T_N_ref']:.1f} s | {r['T_N_ratio']:.2f} | {r['p_time_wilcoxon']:.2g} | "
                     f"{100 * r['colour_bias']:.1f} pt |")
    return "\n".join(lines) + "\n"
