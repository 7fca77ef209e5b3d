"""The consensus time's growth with the swarm size: fits on closed forms, rows and figure."""

import json

import numpy as np
import pytest

from cdmjax.analysis import figures, scaling

N = [20, 50, 100, 200, 500, 1000]


def test_a_power_law_gives_its_exponent_and_a_constant_no_growth():
    fit = scaling.growth_fit(N, [7.0 * n ** 0.5 for n in N])
    assert fit["alpha"] == pytest.approx(0.5) and fit["alpha_low"] == pytest.approx(0.5)
    flat = scaling.growth_fit(N, [90.0, 91.0, 89.0, 90.5, 89.5, 90.0])
    assert flat["alpha_low"] < 0 < flat["alpha_high"] and flat["grows"] == "no growth"
    assert (flat["sizes"], flat["n_min"], flat["n_max"]) == (6, 20, 1000)


def test_log_n_linear_and_power_growth_are_told_apart_by_aic():
    log_n = scaling.growth_fit(N, [30 + 20 * np.log(n) for n in N])
    assert log_n["grows"] == "closest to log N" and log_n["best_fit"] == "log"
    assert log_n["weight_log"] == pytest.approx(1.0) and log_n["aic_log"] < log_n["aic_power"]
    linear = scaling.growth_fit(N, [30 + 0.5 * n for n in N])
    assert linear["grows"] == "closest to N" and linear["weight_linear"] == pytest.approx(1.0)
    assert 0 < log_n["alpha"] < linear["alpha"] < 1
    noisy_power = [7.0 * n ** 0.5 * (1 + 0.01 * (-1) ** i) for i, n in enumerate(N)]
    fit = scaling.growth_fit(N, noisy_power)
    assert fit["best_fit"] == "power" and fit["alpha_low"] < 0.5 < fit["alpha_high"]
    # AIC of n points with RSS r and 3 parameters: n ln(r / n) + 6; equal-RSS fits weigh alike
    assert scaling._aic(6.0, 6) == pytest.approx(6.0)


def test_kaplan_meier_counts_the_censored_runs_at_the_duration():
    # 10, 20, 30 s and one run without a consensus in 100 s: the survival curve is 3/4 from
    # 10 s, 1/2 from 20 s, 1/4 from 30 s to 100 s: area 10 + 7.5 + 5 + 17.5 = 40 = the mean of
    # min(T, 100); the median where it reaches 1/2, 20 s (the finished runs' mean would be 20)
    km = scaling.km_summary([10.0, 20.0, 30.0, np.nan], 100.0)
    assert km == dict(restricted_mean=pytest.approx(40.0), median=20.0, censored=0.25)
    # more than half censored: no median, and the restricted mean is near the duration
    km = scaling.km_summary([10.0, np.nan, np.nan], 100.0)
    assert np.isnan(km["median"]) and km["restricted_mean"] == pytest.approx(70.0)
    assert scaling.km_summary([np.nan, np.nan], 50.0)["restricted_mean"] == 50.0


def test_too_few_sizes_are_refused():
    with pytest.raises(ValueError, match="three swarm sizes"):
        scaling.growth_fit([20, 50, 100], [60.0, float("nan"), 80.0])


def _rows():
    rows = []
    for n in N[:4]:
        for dom, shift in (("White", -1.0), ("Black", 1.0)):  # the colours' means averaged: 10 ln N
            rows.append(dict(mechanism="hc2", rho=0.52, n_robots=n, dominant=dom,
                             mean_consensus_time=10 * np.log(n) + shift, consensus_fraction=0.9 if n == 200 else 1.0))
        rows.append(dict(mechanism="vm", rho=0.52, n_robots=n, dominant="White",
                         mean_consensus_time=float("nan") if n > 50 else 100.0, consensus_fraction=0.5))
    return rows


def test_rows_average_the_colours_and_state_the_censored_share(tmp_path):
    rows = _rows()
    growth = scaling.growth_rows(rows)
    assert [g["mechanism"] for g in growth] == ["hc2"]  # vm: two sizes with a consensus time only
    g = growth[0]
    want = scaling.growth_fit(N[:4], [10 * np.log(n) for n in N[:4]])
    assert g["time"] == "mean"  # rows without a restricted mean: the finished runs' mean
    assert g["alpha"] == pytest.approx(want["alpha"]) and g["censored_max"] == pytest.approx(0.1)
    figures.growth_figure(rows, growth, tmp_path / "growth")
    panel = json.loads((tmp_path / "growth.json").read_text())[0]
    line = next(x for x in panel["lines"] if x["label"].startswith("HC2"))
    assert line["x"] == N[:4] and line["y"] == pytest.approx([10 * np.log(n) for n in N[:4]])
    assert f"alpha {want['alpha']:.2f}" in line["label"]


def test_a_size_without_any_consensus_is_left_out_of_the_fit_but_counted_as_censored():
    rows = [dict(mechanism="mr", rho=0.82, n_robots=n, dominant=d, mean_consensus_time=10 * np.log(n),
                 restricted_mean_consensus_time=10 * np.log(n), consensus_fraction=1.0)
            for n in N[:4] for d in ("White", "Black")]
    rows += [dict(mechanism="mr", rho=0.82, n_robots=1000, dominant=d, mean_consensus_time=float("nan"),
                  restricted_mean_consensus_time=1600.0, consensus_fraction=0.0) for d in ("White", "Black")]
    g = scaling.growth_rows(rows)[0]
    assert (g["sizes"], g["n_max"], g["censored_max"]) == (4, 200, 1.0) and g["time"].startswith("restricted")
