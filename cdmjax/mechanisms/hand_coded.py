"""Hand-coded decision mechanisms: voter model, majority rule, HC1, HC2 (as the paper defines them),
Valentini et al.'s (2016) direct comparison, and this project's HC3 and two rules of the
speed-accuracy front."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from cdmjax.mechanisms.base import DecisionInputs
from cdmjax.swarm.numerics import pick, uniform


def voter_model(key: jax.Array, x: DecisionInputs, params=None) -> jnp.ndarray:
    """VM: adopt the opinion of a uniformly random queue entry; keep o(t-1) if Q is empty."""
    idx = jnp.floor(uniform(key) * x.size).astype(jnp.int32)
    return jnp.where(x.size > 0, pick(x.queue, idx), x.o.astype(jnp.int32))


def majority_rule(key: jax.Array, x: DecisionInputs, params=None) -> jnp.ndarray:
    """MR: majority over the queue plus the robot's own opinion; a tie keeps o(t-1), or,
    with `params` given, goes to that colour (1 White, 0 Black): the original ARGoS
    code sent ties to colour index 0, which in its runs was the dominant colour."""
    white = jnp.round(x.w * x.size) + x.o
    total = x.size + 1.0
    tie = x.o.astype(jnp.int32) if params is None else jnp.asarray(params, jnp.int32)
    return jnp.where(2 * white > total, 1, jnp.where(2 * white < total, 0, tie))


def hc1(key: jax.Array, x: DecisionInputs, params=None) -> jnp.ndarray:
    """HC1 (Eq. 7): White iff 0.75 w + 0.25 g >= 0.5."""
    return (0.75 * x.w + 0.25 * x.g >= 0.5).astype(jnp.int32)


def hc2(key: jax.Array, x: DecisionInputs, params=None) -> jnp.ndarray:
    """HC2 (Alg. 1): keep o if l = 0; White if w >= 0.75; Black if w <= 0.25; else g."""
    ground = x.g.astype(jnp.int32)
    by_w = jnp.where(x.w >= 0.75, 1, jnp.where(x.w <= 0.25, 0, ground))
    return jnp.where(x.size == 0, x.o.astype(jnp.int32), by_w)


def hc3(key: jax.Array, x: DecisionInputs, params=None) -> jnp.ndarray:
    """HC3, distilled from the multi-difficulty networks (their best, evo0, is this rule on
    57 of the 60 valid inputs): HC2, except that a 3-to-1 queue (w = 0.75 or 0.25) is
    overruled when the robot's own opinion and its ground sensor both say the minority
    colour (then g); keep o if Q is empty."""
    g, o = x.g.astype(jnp.int32), x.o.astype(jnp.int32)
    white = (x.w > 0.75) | ((x.w >= 0.75) & ~((g == 0) & (o == 0)))
    black = (x.w < 0.25) | ((x.w <= 0.25) & ~((g == 1) & (o == 1)))
    by_w = jnp.where(white, 1, jnp.where(black, 0, g))
    return jnp.where(x.size == 0, o, by_w)


def hc3_evo2(key: jax.Array, x: DecisionInputs, params=None) -> jnp.ndarray:
    """HC3's precursor, distilled from CMA_ES's evo2 of the strategy comparison (evolved at
    rho* = 0.25 only) and made colour-symmetric: follow the queue's majority colour unless
    the robot's own opinion and its ground sensor both say the other colour and the queue
    is not unanimous with 3 or more entries; a tied queue goes to g; keep o if Q is empty."""
    n_white = jnp.round(x.w * x.size)
    n_black = x.size - n_white
    majority = (n_white > n_black).astype(jnp.int32)
    o, g = x.o.astype(jnp.int32), x.g.astype(jnp.int32)
    overruled = (g == o) & (g != majority) & ~((jnp.minimum(n_white, n_black) == 0) & (x.size >= 3))
    decided = jnp.where(n_white == n_black, g, jnp.where(overruled, g, majority))
    return jnp.where(x.size == 0, o, decided)


def hc2_ground_short(key: jax.Array, x: DecisionInputs, params=None) -> jnp.ndarray:
    """A rule of the speed-accuracy front (the table front's front8, the most accurate of
    those within 1.10 x HC2's time in every cell): HC2, except that with one or two
    messages the robot follows its ground sensor; keep o if Q is empty."""
    return jnp.where((x.size >= 1) & (x.size <= 2), x.g.astype(jnp.int32), hc2(key, x))


def hc2_ground_empty(key: jax.Array, x: DecisionInputs, params=None) -> jnp.ndarray:
    """A rule of the speed-accuracy front (the table front's front17, faster than HC2):
    HC2, except that an empty queue follows the ground sensor, a single message that g
    and o both contradict is ignored (keep o), and a 2-to-1 queue of three whose majority
    o agrees with keeps o."""
    g, o = x.g.astype(jnp.int32), x.o.astype(jnp.int32)
    n_white = jnp.round(x.w * x.size)
    lone = (x.size == 1) & (g == o)
    split_three = (x.size == 3) & (n_white >= 1) & (n_white <= 2) & (o == (n_white == 2))
    return jnp.where(x.size == 0, g, jnp.where(lone | split_three, o, hc2(key, x)))


def direct_comparison(key: jax.Array, x: DecisionInputs, params=None) -> jnp.ndarray:
    """DC (Valentini et al. 2016): pick a uniformly random queue entry (as VM does) and
    adopt its opinion if the quality its sender sent is higher than the robot's own;
    keep o(t-1) otherwise or if Q is empty."""
    idx = jnp.floor(uniform(key) * x.size).astype(jnp.int32)
    better = (x.size > 0) & (pick(x.quality, idx) > x.own_quality)
    return jnp.where(better, pick(x.queue, idx), x.o.astype(jnp.int32))
