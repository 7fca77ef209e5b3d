"""The paper's figures from saved results (no simulation): Fig. 3, 4, 5 and 6."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from cdmjax.analysis.tables import LABEL, _is_individual, _mech_order  # noqa: E402

COLOURS = {"White": "0.75", "Black": "0.15"}


def save(fig, out_base) -> list[str]:
    """Save a figure as PNG and PDF next to each other; returns the paths."""
    out_base = Path(out_base)
    out_base.parent.mkdir(parents=True, exist_ok=True)
    paths = []
    for ext in ("png", "pdf"):
        p = out_base.with_suffix("." + ext)
        tmp = p.with_name("." + p.name + ".tmp." + ext)
        fig.savefig(tmp, dpi=150, bbox_inches="tight")
        tmp.replace(p)
        paths.append(str(p))
    plt.close(fig)
    return paths


def _rows_by(rows):
    return {(r["mechanism"], r["dominant"], float(r["rho"])): r for r in rows}


def fig6(rows: list[dict], out_base) -> list[str]:
    """E_N (top) and mean T_N (bottom) per mechanism for each rho*, White and Black bars."""
    idx = _rows_by(rows)
    rhos = sorted({float(r["rho"]) for r in rows})
    mechs = _mech_order(list(dict.fromkeys(r["mechanism"] for r in rows)))
    individuals = sorted({r["mechanism"] for r in rows if _is_individual(r["mechanism"])})
    fig, axes = plt.subplots(2, len(rhos), figsize=(3.2 * len(rhos), 5.6), squeeze=False, sharey="row")
    x = np.arange(len(mechs))
    for j, rho in enumerate(rhos):
        for i, (metric, label, scale) in enumerate(
                [("exit_probability", "exit probability $E_N$ [%]", 100.0),
                 ("mean_consensus_time", r"mean consensus time $\overline{T}_N$ [s]", 1.0)]):
            ax = axes[i, j]
            for k, dom in enumerate(("White", "Black")):
                vals = [scale * float(idx[(m, dom, rho)][metric]) if (m, dom, rho) in idx else np.nan
                        for m in mechs]
                ax.bar(x + (k - 0.5) * 0.38, vals, 0.38, color=COLOURS[dom], edgecolor="k",
                       linewidth=0.5, label=f"{dom}-dominant")
                if individuals and "EVO" in mechs:
                    pts = [scale * float(idx[(m, dom, rho)][metric]) for m in individuals
                           if (m, dom, rho) in idx]
                    if pts:
                        ax.boxplot(pts, positions=[mechs.index("EVO") + (k - 0.5) * 0.38], widths=0.25,
                                   showfliers=False, manage_ticks=False)
            ax.set_xticks(x, [LABEL.get(m, m) for m in mechs], fontsize=8)
            if j == 0:
                ax.set_ylabel(label, fontsize=9)
            if i == 0:
                ax.set_title(rf"$\rho^* = {rho:g}$", fontsize=10)
                ax.set_ylim(0, 105)
            ax.grid(axis="y", alpha=0.3)
    axes[0, 0].legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    return save(fig, out_base)


def fig3(rows: list[dict], out_base, rhos=None) -> list[str]:
    """Per evolved individual: mean T_N and E_N, White and Black bars, with the majority
    rule's speed and the voter model's accuracy as dashed reference lines (Fig. 3)."""
    idx = _rows_by(rows)
    individuals = sorted({r["mechanism"] for r in rows if _is_individual(r["mechanism"])},
                         key=lambda m: int(m[3:]))
    rhos = rhos or sorted({float(r["rho"]) for r in rows})
    fig, axes = plt.subplots(len(rhos), 2, figsize=(10, 2.6 * len(rhos)), squeeze=False)
    x = np.arange(len(individuals))
    for i, rho in enumerate(rhos):
        for j, (metric, label, scale) in enumerate(
                [("mean_consensus_time", r"$\overline{T}_N$ [s]", 1.0),
                 ("exit_probability", r"$E_N$ [%]", 100.0)]):
            ax = axes[i, j]
            for k, dom in enumerate(("White", "Black")):
                vals = [scale * float(idx[(m, dom, rho)][metric]) if (m, dom, rho) in idx else np.nan
                        for m in individuals]
                ax.bar(x + (k - 0.5) * 0.4, vals, 0.4, color=COLOURS[dom], edgecolor="k", linewidth=0.5,
                       label=f"{dom}-dominant")
            ref = ("mr", min) if metric == "mean_consensus_time" else ("vm", max)
            refs = [scale * float(idx[(ref[0], d, rho)][metric]) for d in ("White", "Black")
                    if (ref[0], d, rho) in idx]
            refs = [v for v in refs if not math.isnan(v)]
            if refs:
                ax.axhline(ref[1](refs), color="r", ls="--", lw=1,
                           label=("MR speed" if ref[0] == "mr" else "VM accuracy"))
            ax.set_xticks(x, [f"run {m[3:]}" for m in individuals], fontsize=7, rotation=45)
            ax.set_ylabel(label)
            ax.set_title(rf"{label.split(' ')[0]} for $\rho^* = {rho:g}$", fontsize=9)
            ax.legend(fontsize=6)
    fig.tight_layout()
    return save(fig, out_base)
