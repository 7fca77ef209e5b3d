"""Redraw Table 1 and Figs. 3-6 from saved results, without simulating.

    python -m experiments.report --results results --out results/report

--results is a folder holding (itself or in sub-folders) the benchmark's summary.csv
and, optionally, the benchmark's runs.csv.gz and the analysis' shap.csv and inputs.csv.
Writes table1.md, table1.tex, fig3/fig4/fig5/fig6 as PNG and PDF (each figure only when
its data is there) and, when runs.csv.gz holds evolved networks and VM/MR, the paper's
claims about the networks: evolved_vs_rules.md/.csv, evolved_networks.csv and
evolved_replicates.csv, printed per replicate and pooled (with the
analysis' symmetry.csv also bias_vs_asymmetry.md: does a network's colour asymmetry on
the valid inputs predict its measured colour bias?), and with HC2 among them target.md/.csv
(each network against the speed-accuracy target). An analysis' approaches.md (SHAP's
counts) is copied and its counts printed.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from cdmjax.commands._flags import HelpFormatter
from cdmjax import io
from cdmjax.analysis import figures, tables
from cdmjax.evolution.individuals import is_network


def find(root: Path, name: str) -> Path | None:
    """The shallowest file called `name` under root (None if there is none)."""
    hits = sorted(root.rglob(name), key=lambda p: (len(p.parts), str(p)))
    return hits[0] if hits else None


def parser() -> argparse.ArgumentParser:
    """The flags of `cdmjax report`."""
    ap = argparse.ArgumentParser(prog="cdmjax report", description=__doc__,
                                 formatter_class=HelpFormatter)
    ap.add_argument("--results", required=True, help="folder with summary.csv (and shap.csv, inputs.csv)")
    ap.add_argument("--out", default="results/report", help="output folder")
    return ap


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    root, out = Path(args.results), Path(args.out)
    summary = find(root, "summary.csv") if root.is_dir() else None
    if summary is None:
        print(f"error: no summary.csv under {root}", file=sys.stderr)
        return 2
    try:
        io.check_out_folder(out)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    rows = io.read_csv(summary)
    for r in rows:
        r["rho"] = float(r["rho"])
    written, claims = [], []
    io.atomic_write_text(out / "table1.md", tables.table1_markdown(rows))
    io.atomic_write_text(out / "table1.tex", tables.table1_latex(rows))
    written += [str(out / "table1.md"), str(out / "table1.tex")]
    written += figures.fig6(rows, out / "fig6")
    if any(is_network(r["mechanism"]) for r in rows):
        written += figures.fig3(rows, out / "fig3")
    runs = find(root, "runs.csv.gz")
    if runs is not None and any(is_network(r["mechanism"]) for r in rows):
        from cdmjax.analysis import evolved
        from cdmjax.commands.benchmark import write_evolved_vs_rules, write_target

        cells = evolved.cells_from_runs(io.read_csv(runs))
        claims = evolved.replicate_markdown(write_evolved_vs_rules(out, cells))
        written += [str(out / n) for n in ("evolved_vs_rules.md", "evolved_vs_rules.csv", "evolved_networks.csv",
                                               "evolved_replicates.csv")]
        written += write_target(out, cells)
        symmetry = find(root, "symmetry.csv")
        if symmetry is not None:
            b_rows, b_corr = evolved.bias_vs_asymmetry(cells, io.read_csv(symmetry))
            io.atomic_write_text(out / "bias_vs_asymmetry.md", evolved.bias_markdown(b_rows, b_corr))
            written.append(str(out / "bias_vs_asymmetry.md"))
    shap_csv, inputs_csv = find(root, "shap.csv"), find(root, "inputs.csv")
    if shap_csv:
        written += figures.fig4(io.read_csv(shap_csv), out / "fig4")
    if inputs_csv:
        written += figures.fig5(io.read_csv(inputs_csv), out / "fig5")
    approaches = find(root, "approaches.md")
    if approaches is not None:
        io.atomic_write_text(out / "approaches.md", approaches.read_text())
        written.append(str(out / "approaches.md"))
    print("\n".join(written))
    # the paper's claims about the networks, as counted from the stored results
    if claims:
        print("\n".join(claims))
    if approaches is not None:
        text = approaches.read_text()
        print("\n" + text[text.index("## Paper grouping"):] if "## Paper grouping" in text else text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
