"""A Bayesian rule with a per-robot memory, read from Ebert et al. (2020), "Bayes Bots:
Collective Bayesian decision-making in decentralized robot swarms" (ICRA 2020).

There, every robot keeps a Beta(alpha, beta) posterior over the fill ratio f (the share
of one colour), adds each of its own observations (one every tau seconds) and each
observation a neighbour broadcasts to it, and decides once, for good, when the posterior
puts more than p_c of its mass on one side of 0.5: P(f < 0.5) = I_0.5(alpha, beta) > p_c
gives the one colour, < 1 - p_c the other. With positive feedback ("u+"), a robot that
has decided broadcasts its decision in place of its observations. The authors' code
takes the uniform prior Beta(1, 1), whole-numbered priors, and p_c = 0.95 by default.

Read in this model, where a message carries an opinion:

- the posterior is over the White share; the robot adds every `stride`-th of its own
  ground samples (the samples of its explorations, one every ground_period: a stride
  spaces them, as tau does, since close samples see the same tile);
- at the end of each dissemination it adds the opinions in its queue, each one as one
  observation of that colour (the queue is cleared then, so each message counts once);
- a committed robot keeps its decision for good (and broadcasts it, as under u+);
- an undecided robot holds the colour its posterior favours (P(f < 0.5) below 0.5:
  White, above: Black, exactly 0.5: its opinion before), the opinion it broadcasts:
  in the original an undecided robot broadcasts its observations instead.

With whole-numbered counts, I_0.5(a, b) = P(Binomial(a + b - 1, 1/2) >= a), so the test
against p_c is one of counts: White is credible when a reaches the least count that
makes that tail smaller than 1 - p_c, for its total a + b (Black likewise with b, by
symmetry), and the posterior favours White exactly when a > b. That least count is
tabulated on the host in float64 (`make_params`, up to TABLE_SIZE observations; the
normal approximation beyond): the kernel compares integers, so a decision is the same
bits in every batch (jax.scipy.special.betainc in float32 is neither exact at this
precision nor the same bits in batches of other sizes).
"""

from __future__ import annotations

from functools import lru_cache

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from scipy import stats

from cdmjax.mechanisms.base import DecisionInputs, Memory

TABLE_SIZE = 8192  # totals a + b tabulated exactly


@struct.dataclass
class BayesParams:
    """The rule's parameters (`make_params`; arrays with a leading run axis in a batch).

    Attributes:
        prior_white, prior_black: the Beta prior's alpha and beta (whole numbers).
        stride: every stride-th ground sample of the robot counts as an observation.
        needed: (TABLE_SIZE,) int32, for a total s = a + b the least count of one colour
            at which the posterior is credible for it.
        z: the standard normal's p_c quantile, for totals beyond the table.
    """

    prior_white: jnp.ndarray
    prior_black: jnp.ndarray
    stride: jnp.ndarray
    needed: jnp.ndarray
    z: jnp.ndarray


def needed_counts(threshold: float, size: int = TABLE_SIZE) -> np.ndarray:
    """For every total s < size, the least a with P(Binomial(s - 1, 1/2) >= a) < 1 -
    threshold (so that P(f < 0.5 | Beta(a, s - a)) < 1 - threshold)."""
    q = 1.0 - threshold
    n = np.maximum(np.arange(size) - 1, 0)
    k = stats.binom.isf(q, n, 0.5).astype(np.int64)  # the least k with sf(k) <= q
    a = np.where(stats.binom.sf(k, n, 0.5) < q, k, k + 1) + 1  # sf(a - 1) < q, strictly
    ok = stats.binom.sf(a - 1, n, 0.5) < q
    prev_ok = stats.binom.sf(a - 2, n, 0.5) < q
    if not (ok[1:].all() and not prev_ok[1:].any()):
        raise AssertionError("bayes: the credible counts did not settle")  # never: isf is within one count
    a[0] = 1
    return a.astype(np.int32)


@lru_cache(maxsize=16)
def _needed(threshold: float) -> np.ndarray:
    return needed_counts(threshold)


def make_params(prior_white: int = 1, prior_black: int = 1, threshold: float = 0.95, stride: int = 5) -> BayesParams:
    """The rule's parameters; ValueError for a prior that is not a whole number >= 1, a
    threshold outside (0.5, 1) or a stride below 1."""
    for name, v in (("prior_white", prior_white), ("prior_black", prior_black), ("stride", stride)):
        if int(v) != v or v < 1:
            raise ValueError(f"bayes: {name} must be a whole number >= 1, got {v}")
    if not 0.5 < threshold < 1.0:
        raise ValueError(f"bayes: threshold must lie in (0.5, 1), got {threshold}")
    # NumPy leaves: a constant wherever they are used, also inside a trace (cached)
    return BayesParams(np.int32(prior_white), np.int32(prior_black), np.int32(stride), _needed(float(threshold)),
                       np.float32(stats.norm.ppf(threshold)))


@lru_cache(maxsize=1)
def default_params() -> BayesParams:
    """Beta(1, 1), p_c = 0.95, every 5th ground sample (one a second at 0.2 s)."""
    return make_params()


def _or_default(params: BayesParams | None) -> BayesParams:
    """`params`, or the defaults where a run has none (the registered rule's)."""
    return default_params() if params is None else params


@struct.dataclass
class Belief:
    """One robot's memory: the observations it counted and whether it has decided.

    Attributes:
        white, black: the White and Black observations counted so far (own samples and
            neighbours' opinions), int32.
        samples: its ground samples so far (for the stride), int32.
        committed: it has decided for good.
    """

    white: jnp.ndarray
    black: jnp.ndarray
    samples: jnp.ndarray
    committed: jnp.ndarray


def init(params: BayesParams | None) -> Belief:
    """No observation counted, undecided."""
    zero = jnp.int32(0)
    return Belief(zero, zero, zero, jnp.bool_(False))


def observe(belief: Belief, g: jnp.ndarray, params: BayesParams | None) -> Belief:
    """One ground sample `g` (1 White, 0 Black): counted when it is a stride-th one."""
    p = _or_default(params)
    samples = belief.samples + 1
    counted = (samples % p.stride) == 0
    white = g.astype(jnp.int32)
    return belief.replace(white=belief.white + jnp.where(counted, white, 0),
                          black=belief.black + jnp.where(counted, 1 - white, 0), samples=samples)


def credible(count, total, params: BayesParams) -> jnp.ndarray:
    """Whether `count` observations of one colour in `total` (priors included) make the
    posterior credible for that colour (the table, or the normal approximation beyond)."""
    size = params.needed.shape[-1]
    tabled = jnp.take(params.needed, total, mode="clip")  # beyond the table: its last entry, unused
    s = total.astype(jnp.float32)
    approx = 0.5 * s + 0.5 * params.z * jnp.sqrt(jnp.maximum(s - 1.0, 0.0))  # continuity-corrected tail
    return jnp.where(total < size, count >= tabled, count.astype(jnp.float32) > approx)


def bayes(key: jax.Array, x: DecisionInputs, params: BayesParams | None, belief: Belief):
    """The queue's opinions counted, then: a committed robot keeps its opinion; a
    posterior credible for a colour commits to it; otherwise the favoured colour."""
    p = _or_default(params)
    white = jnp.round(x.w * x.size).astype(jnp.int32)
    belief = belief.replace(white=belief.white + white, black=belief.black + (x.size - white))
    a, b = p.prior_white + belief.white, p.prior_black + belief.black
    sure_white, sure_black = credible(a, a + b, p), credible(b, a + b, p)
    o = x.o.astype(jnp.int32)
    favoured = jnp.where(a > b, 1, jnp.where(a < b, 0, o))
    opinion = jnp.where(belief.committed, o, jnp.where(sure_white, 1, jnp.where(sure_black, 0, favoured)))
    return opinion.astype(jnp.int32), belief.replace(committed=belief.committed | sure_white | sure_black)


def black_probability(belief: Belief, params: BayesParams | None = None) -> float:
    """P(f < 0.5) under the robot's posterior, f the White share, in float64 on the host
    (for reports and tests; the kernel compares counts)."""
    p = _or_default(params)
    a = int(p.prior_white) + int(belief.white)
    b = int(p.prior_black) + int(belief.black)
    return float(stats.beta.cdf(0.5, a, b))


MEMORY = Memory(init=init, observe=observe)
