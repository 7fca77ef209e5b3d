"""compare_variants on hand-made benchmark folders: counts, rules and Fisher's test."""

import json

import numpy as np
import pytest

from cdmjax import io
from cdmjax.commands import compare_variants


def _variant(root, name, hits, vm_e, fitness):
    """A variant folder: ten individuals and a benchmark with `hits` networks more accurate per rho*."""
    d = root / name
    (d / "benchmark").mkdir(parents=True)
    doc = {"format": "cdmjax.best_individuals/1", "n_genes": 19,
           "individuals": [{"run": r, "fitness": f, "generation": 200, "genome": [0.1] * 19} for r, f in enumerate(fitness)]}
    (d / "best_individuals.json").write_text(json.dumps(doc))
    rhos = sorted(hits)
    io.atomic_write_csv(d / "benchmark" / "evolved_vs_rules.csv", [
        dict(rho=rho, networks=10, more_accurate_both_colours=hits[rho], at_100_both_colours=0,
             median_colour_bias=0.1) for rho in rhos])
    io.atomic_write_csv(d / "benchmark" / "evolved_replicates.csv", [
        dict(rho=rho, claim="more_accurate", replicate="all", rate_lo=0.0, rate_hi=0.5) for rho in rhos])
    io.atomic_write_csv(d / "benchmark" / "evolved_networks.csv", [
        dict(network=f"evo{n}", rho=rho, dominant=dom, E_N=0.95 if n < hits[rho] else 0.1)
        for rho in rhos for n in range(10) for dom in ("White", "Black")])
    io.atomic_write_csv(d / "benchmark" / "summary.csv", [
        dict(mechanism=m, dominant=dom, rho=rho, settings=300, exit_probability=vm_e if m == "vm" else 0.5)
        for m in ("vm", "mr") for dom in ("White", "Black") for rho in rhos])
    return d


def test_counts_rules_and_fisher_against_the_baseline(tmp_path, capsys):
    base = _variant(tmp_path, "base", {0.52: 2, 0.67: 3, 0.82: 1}, 0.9, [1.0] * 9 + [0.5])
    var = _variant(tmp_path, "var", {0.52: 8, 0.67: 3, 0.82: 1}, 0.8, [0.8] * 10)
    assert compare_variants.main(["--variant", f"base={base}", "--variant", f"var={var}",
                                  "--out", str(tmp_path / "out")]) == 0
    rows = {(r["variant"], float(r["rho"])): r for r in io.read_csv(tmp_path / "out" / "variants.csv")}
    r = rows[("var", 0.52)]
    # 8 of 10 against 2 of 10: two-sided Fisher p = 2 * (C(10,8)C(10,2) + C(10,9)C(10,1) + C(10,10)C(10,0)) / C(20,10)
    assert float(r["p_fisher_vs_baseline"]) == pytest.approx(2 * (45 * 45 + 10 * 10 + 1) / 184756)
    assert float(rows[("var", 0.67)]["p_fisher_vs_baseline"]) == 1.0
    assert rows[("base", 0.52)]["p_fisher_vs_baseline"] in ("", "nan")
    assert float(r["vm_E_N"]) == 0.8 and float(r["median_best_F"]) == 0.8
    assert float(rows[("base", 0.82)]["median_best_F"]) == 1.0
    md = (tmp_path / "out" / "variants.md").read_text()
    # network scores (hard difficulties met): base 3, 2, 1 and seven 0; var 3, 2, 2, five 1, two 0
    # of the C(20, 10) = 184 756 splits of the twenty scores, a share 0.2803 is as far apart
    p = compare_variants.network_level_test([3, 2, 2, 1, 1, 1, 1, 1, 0, 0], [3, 2, 1] + [0] * 7)
    assert p == pytest.approx(0.28035, abs=5e-5)
    assert f"| var | 12 / 30 | 10 | 1.20 | {p:.3f} |" in md and "| base | 6 / 30 | 10 | 0.60 |  |" in md


def test_the_network_level_test_on_hand_worked_splits():
    # [1, 1] against [0, 0]: of the 6 splits of {1, 1, 0, 0} into two pairs, 2 are as extreme
    assert compare_variants.network_level_test([1, 1], [0, 0]) == pytest.approx(2 / 6)
    assert compare_variants.network_level_test([1, 0], [1, 0]) == 1.0
    # the Monte Carlo form agrees with the exact one
    a, b = [3, 2, 2, 1, 0], [1, 0, 0, 0, 1]
    exact = compare_variants.network_level_test(a, b)
    assert compare_variants.network_level_test(a, b, draws=100) == pytest.approx(exact, abs=0.1)


def test_the_cluster_test_on_hand_worked_splits():
    # runs of 1/2 and 2/2 against 0/2 and 1/2: pooled 3/4 against 1/4; of the 6 splits of
    # the four runs into pairs, 4 are as far apart
    assert compare_variants.cluster_test([(1, 2), (2, 2)], [(0, 2), (1, 2)]) == pytest.approx(4 / 6)
    # runs of unequal size are weighted by their networks: 2/2 against 0/1 and 1/1 is 0.5
    # apart; the split {0/1} against the rest 1.0, {1/1} against the rest 1/3: p = 2/3
    assert compare_variants.cluster_test([(2, 2)], [(0, 1), (1, 1)]) == pytest.approx(2 / 3)
    a, b = [(3, 4), (2, 5), (2, 2), (1, 3), (0, 2)], [(1, 3), (0, 2), (0, 4), (0, 1), (1, 2)]
    assert compare_variants.cluster_test(a, b, draws=200) == pytest.approx(compare_variants.cluster_test(a, b), abs=0.1)


def test_bad_variants_are_refused_before_reading(tmp_path, capsys):
    base = _variant(tmp_path, "base", {0.52: 2}, 0.9, [1.0] * 10)
    for args, message in ((["--variant", f"base={base}"], "at least one variant"),
                          (["--variant", f"base={base}", "--variant", "nameonly"], "NAME=EVOLVED"),
                          (["--variant", f"base={base}", "--variant", f"x={tmp_path / 'none'}"], "no evolved_vs_rules"),
                          (["--variant", f"base={base}", "--variant", f"base={base}"], "share a name")):
        assert compare_variants.main(args + ["--out", str(tmp_path / "out")]) == 2
        assert message in capsys.readouterr().err and not (tmp_path / "out").exists()


def _population(folder, runs, networks, settings=200):
    """A population benchmark's shares.csv, summary.csv and protocol.json: runs {name:
    share at every hard rho*}, networks {name: (distinct networks that succeed, distinct
    networks) at every hard rho*}."""
    import json

    from cdmjax import io
    folder.mkdir(parents=True)
    rows = [dict(rho=rho, level="run", name=name, share=share) for rho in (0.52, 0.67, 0.82)
            for name, share in runs.items()]
    rows.append(dict(rho=0.52, level="pooled", name="all", share=0.99))  # not a run: left out
    io.atomic_write_csv(folder / "shares.csv", rows)
    summary = []
    for name, (hits, n) in networks.items():
        replicate, run = name.split("-")
        summary += [dict(replicate=replicate, run=run, network=f"{name}-{i}",
                         **{f"more_accurate_{rho:g}": i < hits for rho in (0.52, 0.67, 0.82)}) for i in range(n)]
    io.atomic_write_csv(folder / "summary.csv", summary)
    (folder / "protocol.json").write_text(json.dumps(dict(settings=settings, seed=settings)))  # seeds apart: no nesting
    return folder


def test_populations_on_more_settings_are_judged_on_the_first_they_share(tmp_path):
    """Worked by hand: VM's exits [1, 0, 0] in every cell (E_N 1/3 on three settings, 1/2
    on the first two), MR's none; network A exits [1, 1, 0] (2/3 above 1/3; on two, 1
    above 1/2), B [1, 0, 1] (2/3 above 1/3; on two, 1/2, the bar's: not above it, and not
    at the ceiling). Judged on the first two: A alone, 2 copies of 3, share 2/3, 1 of 2
    distinct networks (with the bar left on three settings B would count too)."""
    from cdmjax.config import get_preset, model_record
    cells = [(rho, dom) for rho in (0.52, 0.67, 0.82) for dom in ("White", "Black")]
    raw = tmp_path / "three" / "raw" / "paper-x_s3"
    raw.mkdir(parents=True)
    np.savez(raw / "rules.npz", **{f"{m}_rho{rho:g}_{dom}_exit": np.array(e, bool)
                                   for m, e in (("vm", [1, 0, 0]), ("mr", [0, 0, 0])) for rho, dom in cells})
    np.savez(raw / "s0-run0.npz", copies=np.array([2, 1]),
             **{f"rho{rho:g}_{dom}_exit": np.array([[1, 1, 0], [1, 0, 1]], bool) for rho, dom in cells})
    shares, networks = compare_variants.judged_on(tmp_path / "three", "s0", 2)
    assert shares[0.52] == {"s0-0": pytest.approx(2 / 3)} and networks[0.82] == {"s0-0": (1, 2)}
    assert compare_variants.judged_on(tmp_path / "three", "s0", 3)[1][0.52] == {"s0-0": (2, 2)}
    assert compare_variants.judged_on(tmp_path / "three", "s1", 2) == ({}, {})
    assert compare_variants.judged_on(tmp_path / "three", "s0", 2, runs={"s0-1"}) == ({}, {})
    # a population of three settings beside one of two with the same protocol: judged on two
    record = dict(seed=0, preset="paper", duration=400.0, independent_colours=False,
                  model=model_record(get_preset("paper")))
    for name, settings in (("three", 3), ("two", 2)):
        (tmp_path / name).mkdir(exist_ok=True)
        (tmp_path / name / "protocol.json").write_text(json.dumps(dict(record, settings=settings)))
    io.atomic_write_csv(tmp_path / "two" / "summary.csv", [dict(replicate="s0", run=0, network="n")])
    pops = [("three", {0.52: {"s0-0": 0.0}}, 3, {}, (tmp_path / "three", "s0")),
            ("two", {"x": 1}, 2, {"y": 1}, (tmp_path / "two", ""))]
    judged = compare_variants.on_common_settings(pops)
    assert judged[0][1:4] == (shares, 2, networks) and judged[1] == pops[1]
    for change in (dict(seed=1), dict(duration=200.0), dict(model=dict(record["model"], comm_range=0.5))):
        (tmp_path / "two" / "protocol.json").write_text(json.dumps(dict(record, settings=2, **change)))
        assert compare_variants.on_common_settings(pops) == pops  # other worlds or another model: as they are
    (tmp_path / "three" / "raw" / "paper-y_s2").mkdir()
    with pytest.raises(ValueError, match="one protocol folder"):
        compare_variants.judged_on(tmp_path / "three", "s0", 2)


def test_populations_are_compared_run_by_run_with_an_exact_permutation_test(tmp_path):
    """Worked by hand: baseline runs 0.1, 0.2, 0.3 (replicate s0; s1's run left out),
    variant 0.5, 0.6, 0.7: difference +0.4; of the 20 splits of the six values only the
    observed one and its mirror are as far apart, p = 2 / 20. Network level: the
    baseline's runs 1, 0 and 1 of 2 distinct networks, the variant's 2, 1 and 2 of 2:
    shares 2/6 and 5/6, +0.5; a split of the six runs into three and three is as far
    apart when its three sum to 5 or more or to 2 or less, 6 of the 20, p = 0.3."""
    from cdmjax import io
    base = _population(tmp_path / "base", {"s0-0": 0.1, "s0-1": 0.2, "s0-2": 0.3, "s1-0": 0.9},
                       {"s0-0": (1, 2), "s0-1": (0, 2), "s0-2": (1, 2), "s1-0": (2, 2)}, settings=300)
    var = _population(tmp_path / "var", {"s0-0": 0.5, "s0-1": 0.6, "s0-2": 0.7},
                      {"s0-0": (2, 2), "s0-1": (1, 2), "s0-2": (2, 2)})
    out = tmp_path / "out"
    assert compare_variants.main(["--population-benchmark", f"base={base}:s0", "--population-benchmark", f"var={var}",
                                  "--out", str(out)]) == 0
    rows = io.read_csv(out / "populations.csv")
    got = {(r["population"], r["rho"]): r for r in rows}
    assert set(got) == {(p, rho) for p in ("base", "var") for rho in ("0.52", "0.67", "0.82", "hard")}
    for rho in ("0.52", "0.67", "0.82", "hard"):
        assert int(got["base", rho]["runs"]) == 3 and float(got["base", rho]["mean_share"]) == pytest.approx(0.2)
        assert float(got["var", rho]["diff_vs_baseline"]) == pytest.approx(0.4)
        assert float(got["var", rho]["p_vs_baseline"]) == pytest.approx(0.1)
        assert int(got["base", rho]["networks"]) == 6 and float(got["base", rho]["network_share"]) == pytest.approx(1 / 3)
        assert float(got["var", rho]["network_diff_vs_baseline"]) == pytest.approx(0.5)
        assert float(got["var", rho]["p_network_level"]) == pytest.approx(0.3)
    assert got["base", "0.52"]["settings"] == "300" and (
        "| var | 200 | hard | 3 | 0.600 | +0.400 | 0.100 | 6 | 0.833 | +0.500 | 0.300 |" in (out / "populations.md").read_text())
    # bad input before any work
    assert compare_variants.main(["--population-benchmark", f"base={base}", "--out", str(out)]) == 2
    assert compare_variants.main(["--population-benchmark", f"base={base}:s7", "--population-benchmark", f"var={var}",
                                  "--out", str(out)]) == 2
    assert compare_variants.main(["--population-benchmark", f"base={tmp_path}", "--population-benchmark", f"var={var}",
                                  "--out", str(out)]) == 2
