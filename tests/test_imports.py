"""The package's import graph: modules that import each other, at the top or inside a
function, form a cycle; the package holds none, and the model's leaves import nothing."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1] / "cdmjax"


def import_graph() -> dict[str, set[str]]:
    """{module: the cdmjax modules it imports anywhere in its file} (ast, nothing imported)."""
    modules = {".".join(p.relative_to(ROOT.parent).with_suffix("").parts).removesuffix(".__init__"): p
               for p in ROOT.rglob("*.py")}
    graph = {}
    for name, path in modules.items():
        deps = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                base = node.module
                for alias in node.names:  # `from cdmjax.x import y`: y may be a module of its own
                    deps.add(f"{base}.{alias.name}" if f"{base}.{alias.name}" in modules else base)
            elif isinstance(node, ast.Import):
                deps.update(a.name for a in node.names)
        graph[name] = {d for d in deps if d in modules and d != name}
    return graph


def cycles_among(graph: dict[str, set[str]], prefix: str) -> list[list[str]]:
    """The strongly connected components of more than one module among those under `prefix`."""
    nodes = [n for n in graph if n.startswith(prefix)]
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if not w.startswith(prefix):
                continue
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in nodes:
        if v not in index:
            visit(v)
    return out


def test_the_cycle_finder_on_a_hand_made_graph():
    g = {"p.a": {"p.b"}, "p.b": {"p.a"}, "p.c": {"p.a"}, "q.d": {"p.c"}}
    assert cycles_among(g, "p.") == [["p.a", "p.b"]] and cycles_among(g, "q.") == []


def test_the_evolution_modules_import_each_other_in_no_cycle():
    graph = import_graph()
    assert "cdmjax.evolution.loop" in graph and "cdmjax.evolution.algorithms" in graph["cdmjax.evolution.setup"]
    assert cycles_among(graph, "cdmjax.evolution") == []


def test_no_import_cycle_anywhere_in_the_package():
    graph = import_graph()
    assert "cdmjax.swarm.cpu" in graph["cdmjax.swarm.backend"]  # the graph is read
    assert cycles_among(graph, "cdmjax") == []
    # the leaf numerics import nothing of the package, the CPU's forms only the leaves
    assert graph["cdmjax.swarm.numerics"] == set()
    assert graph["cdmjax.swarm.cpu"] <= {"cdmjax.swarm.layout", "cdmjax.swarm.numerics"}
    # the swarm package loads its modules on first use: importing one of them (as the
    # mechanisms import numerics) pulls in nothing else through the package
    assert graph["cdmjax.swarm"] == set()
