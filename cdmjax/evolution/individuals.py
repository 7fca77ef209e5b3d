"""The evolved-individuals file: the best network of each evolutionary run.

Format (JSON, ``best_individuals.json``)::

    {"format": "cdmjax.best_individuals/1",
     "network": "4-3-1 sigmoid MLP, genome = flax params raveled (jax.flatten_util)",
     "n_genes": 19,
     "individuals": [{"run": 0, "fitness": 1.0, "generation": 600, "genome": [19 floats]}, ...]}

Genome layout (ravel_pytree order): hidden bias (3), hidden kernel (4x3, row = input
w, l, g, o), output bias (1), output kernel (3x1).
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

from cdmjax import io
from cdmjax.mechanisms.network import N_GENES

FORMAT = "cdmjax.best_individuals/1"
FILENAME = "best_individuals.json"
EVO = "EVO"  # the benchmark row of the median over a set of evolved networks


_NAME = re.compile(r"(?:([a-z][a-z0-9_]*)-)?evo(\d+)")


def network_name(run: int, replicate: str = "") -> str:
    """The benchmark row name of evolutionary run `run`'s network: evo<run>, or
    <replicate>-evo<run> (s1-evo3) when several evolutions are benchmarked together."""
    if replicate and not _NAME.fullmatch(f"{replicate}-evo0"):
        raise ValueError(f"a replicate tag is lower-case letters, digits and _, starting with a letter: {replicate!r}")
    return f"{replicate}-evo{int(run)}" if replicate else f"evo{int(run)}"


def is_network(name: str) -> bool:
    """Whether a row name names one evolved network (evo<run> or <replicate>-evo<run>)."""
    return bool(_NAME.fullmatch(name))


def network_key(name: str) -> tuple[str, int]:
    """(replicate tag, run) of a network's row name: the order networks are listed in."""
    m = _NAME.fullmatch(name)
    if not m:
        raise ValueError(f"{name!r} is not an evolved network's row name (evo<run> or <replicate>-evo<run>)")
    return m.group(1) or "", int(m.group(2))


def network_label(name: str) -> str:
    """'run 3', or 's1 run 3' for a replicate's network (the figures' tick labels)."""
    replicate, run = network_key(name)
    return f"{replicate} run {run}" if replicate else f"run {run}"


def replicate_tags(paths) -> list[str]:
    """One row-name tag per evolution: "" for a single one; s<seed> (the seed of its
    setup) for several, or e<k> (its position) where two share a seed."""
    paths = list(paths)
    if len(paths) < 2:
        return [""] * len(paths)
    seeds = []
    for path in paths:
        path = Path(path)
        doc = json.loads((path / FILENAME if path.is_dir() else path).read_text())
        seeds.append(doc.get("setup", {}).get("seed"))
    if None in seeds or len(set(seeds)) < len(seeds):
        return [f"e{k}" for k in range(len(paths))]
    return [f"s{seed}" for seed in seeds]


def save_individuals(path, individuals: list[dict], extra: dict | None = None) -> None:
    """Atomically write individuals [{run, fitness, generation, genome}] to `path`."""
    sizes = {int(np.asarray(i["genome"]).size) for i in individuals}
    if len(sizes) > 1:
        raise ValueError(f"individuals of several genome sizes: {sorted(sizes)}")
    doc = {"format": FORMAT, "network": "the setup's network, genome = flax params raveled (jax.flatten_util)",
           "n_genes": sizes.pop() if sizes else N_GENES, **(extra or {}),
           "individuals": [dict(run=int(i["run"]), fitness=float(i["fitness"]),
                                generation=int(i.get("generation", -1)),
                                genome=[float(g) for g in np.asarray(i["genome"]).ravel()])
                           for i in individuals]}
    io.atomic_write_json(path, doc)


def load_individuals(path) -> list[dict]:
    """Read individuals from a best_individuals.json file or the folder holding one."""
    path = Path(path)
    if path.is_dir():
        path = path / FILENAME
    if not path.exists():
        raise FileNotFoundError(f"no evolved individuals at {path}")
    try:
        doc = json.loads(path.read_text())
    except ValueError as e:
        raise ValueError(f"{path} is not JSON ({e})") from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise ValueError(f"{path} is not a {FORMAT} file")
    n_genes = _genome_size(doc)
    for ind in doc.get("individuals", []):
        genome = ind.get("genome")
        try:
            arr = np.asarray(genome, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"{path}: run {ind.get('run')} has a genome that is not a list of numbers") from None
        if arr.ndim != 1 or arr.size != n_genes:
            raise ValueError(f"{path}: run {ind.get('run')} has a genome of shape {arr.shape}, expected ({n_genes},)")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{path}: run {ind.get('run')} has non-finite genes")
    if not doc.get("individuals"):
        raise ValueError(f"{path} holds no individuals")
    return doc["individuals"]


def _genome_size(doc: dict) -> int:
    """The genome size a best_individuals document's network has (its setup's network;
    the paper network's 19 without one)."""
    network = doc.get("setup", {}).get("network", "ann")
    from cdmjax.mechanisms.networks import genome_size
    try:
        return genome_size(network)
    except ValueError:
        raise ValueError(f"the individuals' network {network!r} is not registered: import the module that "
                         "registers it (--import)") from None


def network_of(path) -> str:
    """The network mechanism the individuals were evolved for (setup.network; "ann" when
    the file predates the field or stores no setup)."""
    path = Path(path)
    if path.is_dir():
        path = path / FILENAME
    doc = json.loads(path.read_text())
    return doc.get("setup", {}).get("network", "ann")


def preset_of(path) -> str | None:
    """The model preset the individuals were evolved under (setup.preset), None when the
    file does not say."""
    path = Path(path)
    if path.is_dir():
        path = path / FILENAME
    return json.loads(path.read_text()).get("setup", {}).get("preset")
