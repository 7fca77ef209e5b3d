"""SHAP explanations of decision networks over every valid input, and decision-input distributions."""

from __future__ import annotations

import numpy as np

FEATURES = ("w", "l", "g", "o")
GROUPS = {"w+l": ("w", "l"), "g": ("g",), "o": ("o",)}
APPROACH = {"w+l": "neighbours' opinions (w+l) first", "g": "ground sensor (g) first",
            "o": "previous opinion (o) first"}


def input_combinations(queue_max: int = 4) -> np.ndarray:
    """Every valid (w, l, g, o): l = k/Q for k = 0..Q, w in {0, 1/k, ..., 1} (w = 0 if k = 0), g, o in {0, 1}."""
    rows = []
    for k in range(queue_max + 1):
        ws = [0.0] if k == 0 else [j / k for j in range(k + 1)]
        for w in ws:
            for g in (0.0, 1.0):
                for o in (0.0, 1.0):
                    rows.append((w, k / queue_max, g, o))
    return np.array(rows, dtype=np.float64)


def shap_values(model, data: np.ndarray, background: np.ndarray | None = None):
    """Exact interventional SHAP values of `model` (X -> (n,) outputs) at `data`.

    Uses shap's Exact explainer with `background` (default: `data`) as the masker
    distribution, so each row's values add up to model(x) - mean(model(background)).
    Returns (values (n, 4), base_value).
    """
    import shap

    background = data if background is None else background
    masker = shap.maskers.Independent(background, max_samples=len(background))
    explainer = shap.explainers.Exact(model, masker, feature_names=list(FEATURES))
    exp = explainer(data, silent=True)
    base = np.asarray(exp.base_values, dtype=float)
    return np.asarray(exp.values, dtype=float), float(np.ravel(base)[0])


def group(values: np.ndarray) -> dict[str, np.ndarray]:
    """SHAP values per feature group: w and l summed into 'w+l'."""
    idx = {f: i for i, f in enumerate(FEATURES)}
    return {name: values[:, [idx[m] for m in members]].sum(axis=1) for name, members in GROUPS.items()}


def mean_abs_importance(values: np.ndarray) -> dict[str, float]:
    """Mean |SHAP| per feature group over the explained inputs."""
    return {k: float(np.mean(np.abs(v))) for k, v in group(values).items()}


def network_model(genome, network: str = "ann"):
    """A numpy callable X (n, 4) -> network output (n,) for one genome.

    The paper's networks: the same forward pass as the flax module, in numpy (shap calls
    the model with many batch shapes, and each new shape would recompile a jitted
    function); for "ann_half_empty", w = 0.5 is fed where l = 0, and "ann_no_bias" reads
    its bias genes as 0, as their mechanisms do. A registered network: its module,
    applied op by op (not jitted, for the same reason).
    """
    import jax.numpy as jnp

    from cdmjax.mechanisms import networks
    from cdmjax.mechanisms.network import unravel, without_biases

    network = network.removesuffix("_direct")
    if network not in networks.PAPER_NETWORKS:
        net, g = networks.network(network), jnp.asarray(genome, jnp.float32)
        return lambda x: np.asarray(net.output(g, jnp.asarray(x, jnp.float32)), float).reshape(len(x))
    if network == "ann_no_bias":
        genome = without_biases(jnp.asarray(genome, jnp.float32))
    p = unravel(np.asarray(genome, np.float32))["params"]
    wh, bh = np.asarray(p["hidden"]["kernel"], float), np.asarray(p["hidden"]["bias"], float)
    wo, bo = np.asarray(p["output"]["kernel"], float), np.asarray(p["output"]["bias"], float)
    sig = lambda z: 1.0 / (1.0 + np.exp(-z))  # noqa: E731
    def forward(x):
        x = np.array(x, float)
        if network == "ann_half_empty":
            x[:, 0] = np.where(x[:, 1] == 0, 0.5, x[:, 0])
        return sig(sig(x @ wh + bh) @ wo + bo)[:, 0]

    return forward


def explain_network(genome, network: str = "ann") -> dict:
    """SHAP of one network over all valid inputs, both ways.

    The paper's: shap's exact 4-feature values, w and l summed (values, importance, top).
    With (w, l) as one player: exact 3-player Shapley values (values3, importance3, top3).
    """
    data = input_combinations()
    model = network_model(genome, network)
    values, base = shap_values(model, data)
    imp = mean_abs_importance(values)
    values3, base3 = shapley_players(model, data)
    imp3 = {k: float(np.mean(np.abs(values3[:, i]))) for i, k in enumerate(PLAYERS)}
    return dict(data=data, values=values, base_value=base, importance=imp, top=max(imp, key=imp.get),
                values3=values3, base_value3=base3, importance3=imp3, top3=max(imp3, key=imp3.get))


def approaches(importances: dict[str, dict[str, float]]) -> dict[str, list[str]]:
    """The paper's three approaches: networks grouped by their highest-impact feature group."""
    out = {k: [] for k in GROUPS}
    for net, imp in importances.items():
        out[max(imp, key=imp.get)].append(net)
    return out


# (w, l) as one player: coalitions never pair a w with an l it cannot occur with.
PLAYERS = {"w+l": (0, 1), "g": (2,), "o": (3,)}

# A network is "undecided" between its top two groups when the second is within this
# fraction of the first: (top - second) / top < UNDECIDED_MARGIN.
UNDECIDED_MARGIN = 0.10


def shapley_players(model, data: np.ndarray, background: np.ndarray | None = None,
                    players: dict[str, tuple[int, ...]] = PLAYERS):
    """Exact interventional Shapley values with groups of features as players.

    v(S)(x) = mean over background rows z of model(x on the features of the players in
    S, z elsewhere); the players' values are the Shapley values of v, enumerating all
    2^P coalitions. With (w, l) as one player every evaluated input keeps a valid (w, l)
    pair of the background. (shap's partition masker would give Owen values, which differ.)
    Returns (values (n, P) in the order of `players`, base value v(empty)).
    """
    from itertools import combinations
    from math import factorial

    data = np.asarray(data, float)
    background = data if background is None else np.asarray(background, float)
    names = list(players)
    n_p, n, m = len(names), len(data), len(background)

    def v(coalition) -> np.ndarray:
        cols = [c for name in coalition for c in players[name]]
        x = np.broadcast_to(background[None], (n, m, data.shape[1])).copy()
        x[:, :, cols] = data[:, None, cols]
        return np.asarray(model(x.reshape(-1, data.shape[1])), float).reshape(n, m).mean(axis=1)

    values = {c: v(c) for k in range(n_p + 1) for c in combinations(names, k)}
    phi = np.zeros((n, n_p))
    for i, name in enumerate(names):
        others = [o for o in names if o != name]
        for k in range(n_p):
            weight = factorial(k) * factorial(n_p - k - 1) / factorial(n_p)
            for c in combinations(others, k):
                with_i = tuple(o for o in names if o in c or o == name)
                phi[:, i] += weight * (values[with_i] - values[c])
    return phi, float(values[()][0])


def margin(importance: dict[str, float]) -> float:
    """(top - second) / top of a network's mean |SHAP| per group."""
    top, second = sorted(importance.values(), reverse=True)[:2]
    return float((top - second) / top) if top > 0 else 0.0


# The paper's count of its ten networks by their highest-impact group (Sec. 5).
PAPER_APPROACHES = {"w+l": 7, "g": 2, "o": 1}


def paper_approaches_probability(importances: dict[str, dict[str, float]]) -> dict:
    """Under the shares of the groups first over these networks (argmax), the multinomial
    probability that ten networks give the paper's counts exactly (pmf), and the chance
    of counts no more likely than the paper's (the exact multinomial test's p)."""
    from itertools import product

    from scipy import stats

    by_argmax = approaches(importances)
    shares = np.array([len(by_argmax[g]) for g in GROUPS], float) / len(importances)
    paper = [PAPER_APPROACHES[g] for g in GROUPS]
    pmf = float(stats.multinomial.pmf(paper, 10, shares))
    every = [c for c in product(range(11), repeat=len(GROUPS) - 1) if sum(c) <= 10]
    probs = np.array([stats.multinomial.pmf([*c, 10 - sum(c)], 10, shares) for c in every])
    return dict(shares=dict(zip(GROUPS, shares.tolist())), pmf=pmf,
                p=float(probs[probs <= pmf * (1 + 1e-9)].sum()))


def approach_counts(importances: dict[str, dict[str, float]], undecided_margin: float = UNDECIDED_MARGIN):
    """{group: networks} by argmax (the paper's count) and the same with networks whose
    top two groups are within `undecided_margin` moved to "undecided"."""
    by_argmax = approaches(importances)
    decided = {k: [n for n in v if margin(importances[n]) >= undecided_margin] for k, v in by_argmax.items()}
    decided["undecided"] = [n for n in importances if margin(importances[n]) < undecided_margin]
    return by_argmax, decided


def input_histogram(decided: np.ndarray, inputs: np.ndarray) -> dict[str, dict[float, int]]:
    """Counts of each value of w, l, g, o over the decisions of a trace."""
    x = np.asarray(inputs)[np.asarray(decided, bool)]
    hist = {}
    for i, f in enumerate(FEATURES):
        vals, counts = np.unique(np.round(x[:, i], 4), return_counts=True)
        hist[f] = {float(v): int(c) for v, c in zip(vals, counts)}
    return hist


def mirror(data: np.ndarray) -> np.ndarray:
    """The inputs with both colours swapped: w -> 1 - w (an empty queue stays w = 0), g -> 1 - g, o -> 1 - o."""
    x = np.array(data, float)
    x[:, 0] = np.where(x[:, 1] > 0, 1.0 - x[:, 0], 0.0)
    x[:, 2], x[:, 3] = 1.0 - x[:, 2], 1.0 - x[:, 3]
    return x


def colour_asymmetry(model, data: np.ndarray | None = None) -> dict:
    """Where a network's decision is not colour-mirrored: inputs x (non-empty queue) with
    decision(mirror(x)) != 1 - decision(x). Such a pair is decided White both times
    ("leans White") or Black both times. Returns counts and the inputs (w, l, g, o) that
    lean each way; a colour-symmetric rule (VM, MR, HC2) has none."""
    data = input_combinations() if data is None else np.asarray(data, float)
    data = data[data[:, 1] > 0]
    d, m = np.asarray(model(data)) >= 0.5, np.asarray(model(mirror(data))) >= 0.5
    white, black = d & m, ~d & ~m
    return dict(inputs=len(data), lean_white=int(white.sum()), lean_black=int(black.sum()),
                white_inputs=data[white], black_inputs=data[black])
