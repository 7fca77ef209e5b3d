"""The paper's figures from saved results (no simulation): Fig. 3, 4, 5 and 6."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib
import matplotlib.collections
import matplotlib.ticker

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from cdmjax.analysis.tables import LABEL, _mech_order, index_rows  # noqa: E402
from cdmjax.evolution.individuals import EVO, is_network, network_key, network_label  # noqa: E402
from cdmjax.swarm.arena import BLACK, COLOURS, WHITE  # noqa: E402

SHADES = {WHITE: "0.75", BLACK: "0.15"}  # bar colour per dominant colour


def _numbers(values) -> list:
    return [None if v is None or (isinstance(v, float) and math.isnan(v)) else v
            for v in np.asarray(values, dtype=float).tolist()]


def plotted(fig) -> list[dict]:
    """What a figure shows, read back from its artists, one dict per panel: its title,
    axis labels and tick labels; each bar series' heights (widths for horizontal bars) and
    label; each line's x and y (reference lines included) and label; each scatter's
    points and sizes; each image's values (NaN as None)."""
    panels = []
    for ax in fig.axes:
        if not ax.get_visible() or not ax.axison and not ax.images:
            continue
        bars = []
        for c in ax.containers:
            if hasattr(c, "patches"):
                horizontal = c.orientation == "horizontal" if hasattr(c, "orientation") else False
                bars.append(dict(label=c.get_label(), values=_numbers(
                    [r.get_width() if horizontal else r.get_height() for r in c.patches])))
        lines = [dict(label=line.get_label(), x=_numbers(line.get_xdata()), y=_numbers(line.get_ydata()))
                 for line in ax.lines]
        points = [dict(x=_numbers(c.get_offsets()[:, 0]), y=_numbers(c.get_offsets()[:, 1]),
                       sizes=_numbers(c.get_sizes())) for c in ax.collections
                  if isinstance(c, matplotlib.collections.PathCollection) and len(c.get_offsets())]
        images = [[_numbers(row) for row in np.ma.filled(np.ma.asarray(im.get_array(), float), np.nan)]
                  for im in ax.images]
        panels.append(dict(title=ax.get_title(), xlabel=ax.get_xlabel(), ylabel=ax.get_ylabel(),
                           xticks=[t.get_text() for t in ax.get_xticklabels()],
                           yticks=[t.get_text() for t in ax.get_yticklabels()],
                           bars=bars, lines=lines, points=points, images=images))
    return panels


def save(fig, out_base) -> list[str]:
    """Save a figure as <out_base>.png and <out_base>.pdf, and the numbers it shows
    (`plotted`) as <out_base>.json; returns the paths (a dot in the base name, as in
    rho0.52, is kept)."""
    from cdmjax import io
    from cdmjax.swarm.devices import is_writer

    out_base = Path(out_base)
    paths = [str(out_base.with_name(f"{out_base.name}.{ext}")) for ext in ("png", "pdf", "json")]
    if not is_writer():  # a multi-process run's other processes write nothing
        plt.close(fig)
        return paths
    out_base.parent.mkdir(parents=True, exist_ok=True)
    fig.canvas.draw()  # tick labels are set at draw time
    for path in paths[:2]:
        p = Path(path)
        tmp = p.with_name("." + p.name + ".tmp" + p.suffix)
        fig.savefig(tmp, dpi=150, bbox_inches="tight")
        tmp.replace(p)
    io.atomic_write_json(Path(paths[2]), plotted(fig))
    plt.close(fig)
    return paths


def fig6(rows: list[dict], out_base) -> list[str]:
    """E_N (top) and mean T_N (bottom) per mechanism for each rho*, White and Black bars."""
    idx = index_rows(rows)
    rhos = sorted({float(r["rho"]) for r in rows})
    mechs = _mech_order(list(dict.fromkeys(r["mechanism"] for r in rows)))
    individuals = sorted({r["mechanism"] for r in rows if is_network(r["mechanism"])})
    fig, axes = plt.subplots(2, len(rhos), figsize=(3.2 * len(rhos), 5.6), squeeze=False, sharey="row")
    x = np.arange(len(mechs))
    for j, rho in enumerate(rhos):
        for i, (metric, label, scale) in enumerate(
                [("exit_probability", "exit probability $E_N$ [%]", 100.0),
                 ("mean_consensus_time", r"mean consensus time $\overline{T}_N$ [s]", 1.0)]):
            ax = axes[i, j]
            for k, dom in enumerate(COLOURS):
                vals = [scale * float(idx[(m, dom, rho)][metric]) if (m, dom, rho) in idx else np.nan
                        for m in mechs]
                ax.bar(x + (k - 0.5) * 0.38, vals, 0.38, color=SHADES[dom], edgecolor="k",
                       linewidth=0.5, label=f"{dom}-dominant")
                if individuals and EVO in mechs:
                    pts = [scale * float(idx[(m, dom, rho)][metric]) for m in individuals
                           if (m, dom, rho) in idx]
                    if pts:
                        ax.boxplot(pts, positions=[mechs.index(EVO) + (k - 0.5) * 0.38], widths=0.25,
                                   showfliers=False, manage_ticks=False)
            ax.set_xticks(x, [LABEL.get(m, m) for m in mechs], fontsize=8)
            if j == 0:
                ax.set_ylabel(label, fontsize=9)
            if i == 0:
                ax.set_title(rf"$\rho^* = {rho:g}$", fontsize=10)
                ax.set_ylim(0, 105)
            ax.grid(axis="y", alpha=0.3)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.tight_layout(rect=(0, 0, 1, 0.94))
    fig.legend(handles[:2], labels[:2], loc="upper center", ncol=2, fontsize=8, frameon=False)
    return save(fig, out_base)


def fig3(rows: list[dict], out_base, rhos=None) -> list[str]:
    """Per evolved individual: mean T_N and E_N, White and Black bars, with the majority
    rule's speed and the voter model's accuracy as dashed reference lines (Fig. 3)."""
    idx = index_rows(rows)
    individuals = sorted({r["mechanism"] for r in rows if is_network(r["mechanism"])}, key=network_key)
    rhos = rhos or sorted({float(r["rho"]) for r in rows})
    fig, axes = plt.subplots(len(rhos), 2, figsize=(10, 2.6 * len(rhos)), squeeze=False)
    x = np.arange(len(individuals))
    for i, rho in enumerate(rhos):
        for j, (metric, label, scale) in enumerate(
                [("mean_consensus_time", r"$\overline{T}_N$ [s]", 1.0),
                 ("exit_probability", r"$E_N$ [%]", 100.0)]):
            ax = axes[i, j]
            for k, dom in enumerate(COLOURS):
                vals = [scale * float(idx[(m, dom, rho)][metric]) if (m, dom, rho) in idx else np.nan
                        for m in individuals]
                ax.bar(x + (k - 0.5) * 0.4, vals, 0.4, color=SHADES[dom], edgecolor="k", linewidth=0.5,
                       label=f"{dom}-dominant")
            ref = ("mr", min) if metric == "mean_consensus_time" else ("vm", max)
            refs = [scale * float(idx[(ref[0], d, rho)][metric]) for d in COLOURS
                    if (ref[0], d, rho) in idx]
            refs = [v for v in refs if not math.isnan(v)]
            if refs:
                ax.axhline(ref[1](refs), color="r", ls="--", lw=1,
                           label=("MR speed" if ref[0] == "mr" else "VM accuracy"))
            ax.set_xticks(x, [network_label(m) for m in individuals], fontsize=7, rotation=45)
            ax.set_ylabel(label)
            ax.set_title(rf"{label.split(' ')[0]} for $\rho^* = {rho:g}$", fontsize=9)
            ax.legend(fontsize=6)
    fig.tight_layout()
    return save(fig, out_base)


def fig4(shap_rows: list[dict], out_base, title: str | None = None) -> list[str]:
    """Mean |SHAP| per feature group (w+l, g, o) for each network, one panel each (Fig. 4)."""
    nets = list(dict.fromkeys(r["network"] for r in shap_rows))
    groups = ["w+l", "g", "o"]
    labels = {"w+l": "$w(t)+l(t)$", "g": "$g(t)$", "o": "$o(t-1)$"}
    cols = min(5, len(nets))
    rows_n = math.ceil(len(nets) / cols)
    fig, axes = plt.subplots(rows_n, cols, figsize=(2.6 * cols, 2.0 * rows_n), squeeze=False)
    vals = {(r["network"], r["feature"]): float(r["mean_abs_shap"]) for r in shap_rows}
    vmax = max(vals.values()) if vals else 1.0
    for k, net in enumerate(nets):
        ax = axes[k // cols, k % cols]
        v = [vals.get((net, g), 0.0) for g in groups]
        order = np.argsort(v)
        ax.barh(range(3), [v[i] for i in order], color="#1f77b4")
        ax.set_yticks(range(3), [labels[groups[i]] for i in order], fontsize=8)
        ax.set_xlim(0, vmax * 1.1)
        ax.set_title(net.replace("evo", "run "), fontsize=9)
        ax.set_xlabel("mean |SHAP value|", fontsize=7)
        ax.tick_params(axis="x", labelsize=7)
    for k in range(len(nets), rows_n * cols):
        axes[k // cols, k % cols].axis("off")
    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    return save(fig, out_base)


def fig5(input_rows: list[dict], out_base, network: str | None = None) -> list[str]:
    """Distribution of the decision inputs w, l, g, o of all robots in one run (Fig. 5)."""
    nets = list(dict.fromkeys(r["network"] for r in input_rows))
    network = network or (nets[0] if nets else None)
    rows = [r for r in input_rows if r["network"] == network]
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.2), sharey=True)
    feats = ["w", "l", "g", "o"]
    names = {"w": "$w(t)$", "l": "$l(t)$", "g": "$g(t)$", "o": "$o(t-1)$"}
    for ax, dom in zip(axes, COLOURS[::-1]):
        sub = [r for r in rows if r["dominant"] == dom]
        total = {f: sum(int(r["count"]) for r in sub if r["feature"] == f) for f in feats}
        for i, f in enumerate(feats):
            pts = [(float(r["value"]), int(r["count"])) for r in sub if r["feature"] == f]
            if not pts:
                continue
            v, c = zip(*pts)
            share = np.array(c) / max(total[f], 1)
            ax.scatter(np.full(len(v), i) + 0.0, v, s=20 + 600 * share, alpha=0.6, color="C0")
            for vv, ss in zip(v, share):
                if ss >= 0.05:
                    ax.annotate(f"{100 * ss:.0f}%", (i + 0.12, vv), fontsize=6, va="center")
        ax.set_xticks(range(4), [names[f] for f in feats])
        ax.set_title(f"dominant feature: {dom} ({network})", fontsize=9)
        ax.set_ylim(-0.1, 1.1)
        ax.set_ylabel("input value")
        ax.grid(alpha=0.3)
    fig.tight_layout()
    return save(fig, out_base)


SWEEP_AXES = {"comm_range": "communication range [m]", "n_robots": "swarm size N",
              "queue_size": r"queue capacity $|Q|_{max}$", "cluster_scale": "floor clustering scale [tiles]"}


def sweep_heatmap(rows: list[dict], metric: str, centre, grid: dict, out_base) -> list[str]:
    """Heat maps of one rho*'s sweep rows: E_N ("E", %) or mean T_N ("T", s) per row
    (mechanism or network) and axis value, one panel per axis (columns) and dominant
    colour (rows); each panel holds the other axes at `centre` (a sweep.Point)."""
    key, label, scale, cmap = {"E": ("exit_probability", r"$E_N$ [%]", 100.0, "viridis"),
                               "T": ("mean_consensus_time", r"$\overline{T}_N$ [s]", 1.0, "magma_r")}[metric]
    names = list(dict.fromkeys(r["mechanism"] for r in rows))
    axes_names = list(SWEEP_AXES)
    vals = {a: [v for v in grid[a]] for a in axes_names}
    for a in axes_names:  # the centre value belongs to every axis's panel
        if getattr(centre, a) not in vals[a]:
            vals[a] = sorted(vals[a] + [getattr(centre, a)])
    data = [float(r[key]) * scale for r in rows if r[key] not in ("", None)]
    finite = [v for v in data if not math.isnan(v)]
    vmin, vmax = (0.0, 100.0) if metric == "E" else (min(finite, default=0.0), max(finite, default=1.0))
    fig, axs = plt.subplots(len(COLOURS), len(axes_names), squeeze=False,
                            figsize=(3.2 * len(axes_names), 0.32 * len(names) * len(COLOURS) + 1.8))
    image = None
    for i, dom in enumerate(COLOURS):
        for j, a in enumerate(axes_names):
            m = np.full((len(names), len(vals[a])), np.nan)
            for r in rows:
                if r["dominant"] != dom or any(float(r[b]) != float(getattr(centre, b)) for b in axes_names if b != a):
                    continue
                v = float(r[a])
                if v in vals[a]:
                    m[names.index(r["mechanism"]), vals[a].index(v)] = float(r[key]) * scale
            ax = axs[i, j]
            image = ax.imshow(m, aspect="auto", cmap=cmap, vmin=vmin, vmax=vmax)
            for (y, x), v in np.ndenumerate(m):
                if not math.isnan(v):
                    ax.text(x, y, f"{v:.0f}", ha="center", va="center", fontsize=6,
                            color="w" if (v - vmin) < 0.5 * (vmax - vmin) else "k")
            ax.set_xticks(range(len(vals[a])), [f"{v:g}" for v in vals[a]], fontsize=7)
            ax.set_yticks(range(len(names)), [LABEL.get(n, n) for n in names] if j == 0 else [], fontsize=7)
            if i == len(COLOURS) - 1:
                ax.set_xlabel(SWEEP_AXES[a], fontsize=8)
            if j == 0:
                ax.set_ylabel(f"{dom}-dominant", fontsize=8)
    rho = rows[0]["rho"] if rows else ""
    fig.suptitle(rf"{label} at $\rho^* = {float(rho):g}$ (other axes at the centre point)", fontsize=10)
    fig.tight_layout(rect=(0, 0, 0.93, 0.96))
    cax = fig.add_axes((0.945, 0.15, 0.012, 0.7))
    fig.colorbar(image, cax=cax).set_label(label, fontsize=8)
    return save(fig, out_base)


def growth_figure(rows: list[dict], growth: list[dict], out_base) -> list[str]:
    """Mean T_N (the colours' means averaged) against the swarm size, one panel per rho*,
    a line per mechanism (the evolved networks thin and grey), the sizes on a log axis;
    each line's label gives the fitted exponent alpha (cdmjax/analysis/scaling.py)."""
    from cdmjax.analysis.scaling import by_size
    sizes = by_size(rows)
    rhos = sorted({rho for _, rho in sizes})
    alpha = {(g["mechanism"], float(g["rho"])): g["alpha"] for g in growth}
    fig, axs = plt.subplots(1, len(rhos), squeeze=False, figsize=(4.6 * len(rhos), 3.6))
    for ax, rho in zip(axs[0], rhos):
        for (name, r), (n, t, _) in sizes.items():
            if r != rho:
                continue
            a = alpha.get((name, rho))
            label = LABEL.get(name, name) + ("" if a is None else f" (alpha {a:.2f})")
            network = is_network(name)
            ax.plot(n, t, "-", color="0.7" if network else None, lw=0.8 if network else 1.5,
                    marker="" if network else "o", ms=3, label="_" + label if network else label)
        ax.set_xscale("log")
        shown = sorted({n for (_, r), (ns, _, _) in sizes.items() if r == rho for n in ns})
        ax.set_xticks(shown, [str(n) for n in shown], fontsize=7)
        ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        ax.set_title(rf"$\rho^* = {rho:g}$", fontsize=10)
        ax.set_xlabel("robots $N$ (arena grown to keep the density)", fontsize=8)
        ax.set_ylabel(r"mean consensus time $\overline{T}_N$ [s]", fontsize=8)
        ax.grid(alpha=0.3)
    axs[0][-1].legend(fontsize=6, loc="best")
    fig.tight_layout()
    return save(fig, out_base)


def front_figure(rows: list[dict], difficulties, out_base) -> list[str]:
    """The speed-accuracy front per difficulty: E_N against mean T_N (both averaged over
    the colours) of the front's rules (a line through them, by T_N), of every named rule
    (a labelled marker) and of the evolved networks (small grey points); rows as
    analysis.front.summary_rows writes them."""
    fig, axes = plt.subplots(1, len(difficulties), figsize=(3.4 * len(difficulties), 3.4), squeeze=False)

    def point(r, rho):
        e = np.mean([float(r[f"E_N_{rho:g}_{d}"]) for d in COLOURS])
        t = np.mean([float(r[f"T_N_{rho:g}_{d}"]) for d in COLOURS])
        return t, 100.0 * e

    for ax, rho in zip(axes[0], difficulties):
        front_pts = sorted(point(r, rho) for r in rows if r["kind"] == "front")
        if front_pts:
            ax.plot(*zip(*front_pts), "-o", color="tab:blue", ms=3, lw=1, label="front rules")
        nets = [point(r, rho) for r in rows if r["kind"] == "network"]
        if nets:
            ax.scatter(*zip(*nets), s=8, color="0.6", label="evolved networks")
        for r in rows:
            if r["kind"] == "named":
                t, e = point(r, rho)
                ax.plot([t], [e], "s", color="tab:red", ms=4, label=LABEL.get(r["rule"], r["rule"]))
                ax.annotate(LABEL.get(r["rule"], r["rule"]), (t, e), fontsize=7, xytext=(3, 3),
                            textcoords="offset points")
        ax.set_title(rf"$\rho^* = {rho:g}$", fontsize=10)
        ax.set_xlabel(r"mean consensus time $\overline{T}_N$ [s]", fontsize=8)
        ax.grid(alpha=0.3)
    axes[0, 0].set_ylabel(r"exit probability $E_N$ [%]", fontsize=9)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    keep = [(h, lab) for h, lab in zip(handles, labels) if lab in ("front rules", "evolved networks")]
    if keep:
        axes[0, 0].legend(*zip(*keep), fontsize=7)
    fig.tight_layout()
    return save(fig, out_base)
