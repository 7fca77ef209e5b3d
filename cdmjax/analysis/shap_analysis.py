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


def network_model(genome):
    """A numpy callable X (n, 4) -> network output (n,) for one genome.

    The same forward pass as the flax module, in numpy: shap calls the model with many
    batch shapes, and each new shape would recompile a jitted function.
    """
    from cdmjax.mechanisms.network import unravel

    p = unravel(np.asarray(genome, np.float32))["params"]
    wh, bh = np.asarray(p["hidden"]["kernel"], float), np.asarray(p["hidden"]["bias"], float)
    wo, bo = np.asarray(p["output"]["kernel"], float), np.asarray(p["output"]["bias"], float)
    sig = lambda z: 1.0 / (1.0 + np.exp(-z))  # noqa: E731
    return lambda x: sig(sig(np.asarray(x, float) @ wh + bh) @ wo + bo)[:, 0]


def explain_network(genome) -> dict:
    """SHAP of one network over all valid inputs: values, grouped mean |SHAP|, top group."""
    data = input_combinations()
    values, base = shap_values(network_model(genome), data)
    imp = mean_abs_importance(values)
    return dict(data=data, values=values, base_value=base, importance=imp, top=max(imp, key=imp.get))


def approaches(importances: dict[str, dict[str, float]]) -> dict[str, list[str]]:
    """The paper's three approaches: networks grouped by their highest-impact feature group."""
    out = {k: [] for k in GROUPS}
    for net, imp in importances.items():
        out[max(imp, key=imp.get)].append(net)
    return out


def input_histogram(decided: np.ndarray, inputs: np.ndarray) -> dict[str, dict[float, int]]:
    """Counts of each value of w, l, g, o over the decisions of a trace."""
    x = np.asarray(inputs)[np.asarray(decided, bool)]
    hist = {}
    for i, f in enumerate(FEATURES):
        vals, counts = np.unique(np.round(x[:, i], 4), return_counts=True)
        hist[f] = {float(v): int(c) for v, c in zip(vals, counts)}
    return hist
