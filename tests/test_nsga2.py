"""NSGA-II's selection on cases worked out by hand, and its variation's rates."""

import numpy as np
import pytest

from cdmjax.evolution import nsga2

# Minimised (T, 1 - E) pairs: a, b, c trade off; d is beaten by b only; e by b and d; f equals b.
POINTS = np.array([[1.0, 4.0], [2.0, 2.0], [4.0, 1.0], [3.0, 3.0], [4.0, 4.0], [2.0, 2.0]])


def test_fronts_of_a_hand_made_set():
    assert nsga2.dominates([2, 2], [3, 3]) and not nsga2.dominates([2, 2], [2, 2])
    assert not nsga2.dominates([1, 4], [2, 2]) and not nsga2.dominates([2, 2], [1, 4])
    assert nsga2.non_dominated_ranks(POINTS).tolist() == [0, 0, 0, 1, 2, 0]
    # a measurement that is missing is the worst: NaN ranks behind every finite value
    assert nsga2.non_dominated_ranks([[1.0, np.nan], [5.0, 5.0], [1.0, 1.0]]).tolist() == [1, 1, 0]
    with pytest.raises(ValueError, match="population, objectives"):
        nsga2.non_dominated_ranks([1.0, 2.0])


def test_crowding_distance_by_hand():
    # four points on one front, evenly spaced: the ends infinite, each inner point
    # (3 - 1) / 3 in each objective, 4/3 in all
    line = np.array([[1.0, 4.0], [2.0, 3.0], [3.0, 2.0], [4.0, 1.0]])
    d = nsga2.crowding_distance(line, np.zeros(4, int))
    assert np.isinf(d[[0, 3]]).all() and d[1:3] == pytest.approx([4 / 3, 4 / 3])
    # uneven: (0,10), (1,9), (9,1), (10,0): inner points (9 - 0) / 10 + (10 - 1) / 10 = 1.8 each
    uneven = np.array([[0.0, 10.0], [1.0, 9.0], [9.0, 1.0], [10.0, 0.0]])
    assert nsga2.crowding_distance(uneven, np.zeros(4, int))[1:3] == pytest.approx([1.8, 1.8])
    # fronts are crowded apart: POINTS' front 0 is a, b, c, f; b and f tie in both objectives
    ranks = nsga2.non_dominated_ranks(POINTS)
    d = nsga2.crowding_distance(POINTS, ranks)
    assert np.isinf(d[[0, 2, 3, 4]]).all()  # ends of front 0, and the single points of fronts 1 and 2
    # sorted by objective 1 (stable): a(1), b(2), f(2), c(4): b gets (2 - 1) / 3, f (4 - 2) / 3;
    # by objective 2: c(1), b(2), f(2), a(4): b gets (2 - 1) / 3, f (4 - 2) / 3
    assert d[1] == pytest.approx(2 / 3) and d[5] == pytest.approx(4 / 3)


def test_survivors_by_front_then_crowding_with_copies_last():
    # f copies b: b is crowded among a, b, c alone ((4 - 1) / 3 + (4 - 1) / 3 = 2, after the
    # ends a and c), then d (front 1), e (front 2), and the copy f after every first row
    assert nsga2.survivors(POINTS, 6).tolist() == [0, 2, 1, 3, 4, 5]
    assert sorted(nsga2.survivors(POINTS, 3).tolist()) == [0, 1, 2]  # the ends and b, not its copy
    genomes = np.arange(6)[:, None]
    kept, f, v = nsga2.next_generation(genomes[:3], POINTS[:3], genomes[3:], POINTS[3:])
    assert sorted(kept[:, 0].tolist()) == [0, 1, 2] and f.shape == (3, 2) and v is None
    # without the copy: the same three, by front and crowding alone
    assert sorted(nsga2.survivors(POINTS[:5], 3).tolist()) == [0, 1, 2]
    # a copy of the objectives with another violation is no copy
    assert sorted(nsga2.survivors(POINTS[[1, 5]], 2, violation=[0.0, 1.0]).tolist()) == [0, 1]
    assert nsga2.survivors(np.ones((4, 2)), 2).tolist() == [0, 1]  # copies only: by index


def test_constrained_domination():
    # a (feasible) and b, c (infeasible by 2 and by 1): every feasible row beats every infeasible
    # one whatever the objectives, and the smaller violation wins among the infeasible
    f = np.array([[5.0, 5.0], [1.0, 1.0], [2.0, 2.0], [4.0, 6.0]])
    v = np.array([0.0, 2.0, 1.0, 0.0])
    assert nsga2.non_dominated_ranks(f, v).tolist() == [0, 2, 1, 0]
    assert nsga2.non_dominated_ranks(f).tolist() == [2, 0, 1, 2]  # unconstrained: the objectives alone
    kept, _, kept_v = nsga2.next_generation(np.arange(2)[:, None], f[:2], np.arange(2, 4)[:, None], f[2:],
                                            v[:2], v[2:])
    assert sorted(kept[:, 0].tolist()) == [0, 3] and kept_v.tolist() == [0.0, 0.0]


def test_tournaments_prefer_the_lower_front_then_the_less_crowded():
    rng = np.random.default_rng(0)
    ranks, crowd = np.array([0, 1]), np.array([0.0, np.inf])
    picks = nsga2.tournament(rng, ranks, crowd, 4000)
    # a pair holding row 0 picks it: P(row 1) = P(both draws row 1) = 1/4
    assert abs(np.mean(picks == 1) - 0.25) < 0.03
    picks = nsga2.tournament(rng, np.array([0, 0]), np.array([1.0, 2.0]), 4000)
    assert abs(np.mean(picks == 1) - 0.75) < 0.03


def test_variation_keeps_the_representation_and_its_rates():
    rng = np.random.default_rng(1)
    zeros, ones = np.zeros((500, 30), np.int8), np.ones((500, 30), np.int8)
    # identical parents: crossover changes nothing, so the children differ by the flips alone (1/30 a bit)
    flips = nsga2.vary_bits(rng, zeros).mean()
    assert abs(flips - 1 / 30) < 0.005 and set(np.unique(nsga2.vary_bits(rng, ones))) <= {0, 1}
    mixed = np.where(np.arange(500)[:, None] % 2 == 0, zeros, ones)  # each child's parents differ in every bit
    assert abs(nsga2.vary_bits(rng, mixed, flip=0.0).mean() - 0.5) < 0.01
    reals = rng.uniform(-1, 1, (400, 19))
    kids = nsga2.vary_reals(rng, reals, -1.0, 1.0)
    assert kids.shape == reals.shape and kids.min() >= -1 and kids.max() <= 1
    same = nsga2.vary_reals(rng, np.full((400, 19), 0.3), -1.0, 1.0, mutate=0.0)
    assert np.allclose(same, 0.3)  # identical parents, no mutation: the child is the parent
    # SBX spreads around the parents' mean, symmetrically
    pair = np.tile([[0.0], [0.5]], (2000, 1))
    spread = nsga2.vary_reals(rng, pair, -1.0, 1.0, mutate=0.0)
    assert abs(spread.mean() - 0.25) < 0.01
    with pytest.raises(ValueError, match="representation"):
        nsga2.offspring(rng, zeros[:4], np.zeros((4, 2)), "trees")
