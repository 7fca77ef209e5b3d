import atexit
import itertools
import os
import shutil
import tempfile

os.environ.setdefault("JAX_PLATFORMS", "cpu")
# One persistent compilation cache for the whole test session, shared by pytest-xdist's
# workers and the subprocesses of the device, process and notebook tests: many tests build
# the same kernel again (a new Evolution, a command's main, another process), and XLA's CPU
# compile is most of what such a test costs; a kernel found in the cache is the same
# executable. A size limit turns on JAX's file lock (the filelock package) around every
# read and write of the cache, so that no process reads an entry another is writing. With
# the limit, every write also scans the whole cache (JAX's eviction check), so only the
# compiles that take half a second or more are kept: a few hundred kernels, not the
# thousands of single operations that compile in milliseconds.
if "JAX_COMPILATION_CACHE_DIR" not in os.environ:
    _cache = tempfile.mkdtemp(prefix="cdmjax-test-xla-")
    atexit.register(shutil.rmtree, _cache, ignore_errors=True)
    os.environ.update(JAX_COMPILATION_CACHE_DIR=_cache, JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0.5",
                      JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES="0",
                      JAX_COMPILATION_CACHE_MAX_SIZE=str(64 << 30))

import pytest  # noqa: E402

from cdmjax.config import get_preset  # noqa: E402


def pytest_xdist_auto_num_workers(config):
    """`-n auto` (the default run's): one test process per core this process may use, at
    most 4. Each takes up to about 3 GB, and XLA's CPU compile, most of what a test costs
    here, runs on one core."""
    usable = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else range(os.cpu_count() or 1)  # Linux only
    return max(1, min(4, len(usable)))


def pytest_collection_modifyitems(config, items):
    """The `heavy` tests first: xdist's workers take the rest as they come free, so that the
    run does not end with one worker on a minute-long test and the other idle."""
    items.sort(key=lambda item: item.get_closest_marker("heavy") is None)  # stable: file order otherwise


CHROMIUM_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync")


@pytest.fixture(scope="session")
def chromium():
    """The headless browser's command line (Debian's chromium): skips without one, except in
    CI (CI=true), where a missing browser fails the test (.ci/run installs it)."""
    path = next((shutil.which(n) for n in ("chromium", "chromium-browser", "google-chrome") if shutil.which(n)), None)
    if path is None:
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail("CI=true and no chromium found: .ci/run installs Debian's chromium")
        pytest.skip("no chromium on this machine; .ci/run installs Debian's chromium")
    return [path, *CHROMIUM_FLAGS]


@pytest.fixture(scope="session")
def preset():
    return get_preset("paper")


def flat_state(state) -> dict:
    """A SwarmState's arrays under flat names (those of cdmjax/reference.py's state dict)."""
    b, w, p, q = state.body, state.walk, state.phase, state.queue
    return dict(position=b.position, heading=b.heading, motion=w.mode, straight_left=w.straight_left,
                rotate_left=w.rotate_left, turn_dir=w.turn_dir, target=w.target, zeta=w.zeta,
                detected=w.detected, nearest=w.nearest, opinion=state.opinion, disseminating=p.disseminating,
                phase_left=p.phase_left, samples=p.samples, matches=p.matches, heard_once=p.heard_once,
                quality=p.quality, queue_ids=q.ids, queue_ops=q.ops, queue_quals=q.quals, queue_count=q.count)


@pytest.fixture(autouse=True)
def _plain_backend(request, monkeypatch):
    """Tests marked `plain_backend` run under the plain forms of the backend's operations
    (`CDMJAX_POLICY=plain` for the commands and subprocesses they start, and the process's
    default execution): what they check (a command's outputs, a resume, a cache, an
    evolution's bookkeeping) does not depend on the forms, which give the same results
    bit for bit (test_backend.py, test_fingerprint.py), and their kernels compile in less
    time than the CPU's forms. The forms themselves, the goldens, the fingerprints
    and the paper's cells run under the CPU's."""
    if request.node.get_closest_marker("plain_backend") is None:
        yield
        return
    import dataclasses

    from cdmjax.swarm import devices
    before = devices.default_execution()
    monkeypatch.setenv("CDMJAX_POLICY", "plain")
    devices.set_default_execution(dataclasses.replace(before, policy="plain"))
    yield
    devices.set_default_execution(before)


@pytest.fixture(scope="module", autouse=True)
def _fresh_jax_caches():
    """Drop JAX's compiled executables after each test module. One process compiling
    every kernel variant of the suite crashed XLA's CPU compiler (a segfault inside
    backend_compile, twice at the same test, which passes alone); dropping the caches
    bounds what accumulates, at the price of recompiling a few shared kernels."""
    yield
    import jax

    jax.clear_caches()


# every decision input of a queue of q, for the rules' tests (test_mechanisms, test_table)
def all_inputs(q=4):
    """Every queue content (size 0..q, every opinion sequence), ground and own opinion."""
    for size in range(q + 1):
        for ops in itertools.product([0, 1], repeat=size):
            for g in (0, 1):
                for o in (0, 1):
                    yield list(ops) + [0] * (q - size), size, g, o


def batch_inputs(q=4):
    import jax.numpy as jnp  # here, not at import: conftest loads before any test picks its devices
    from cdmjax.mechanisms import make_inputs
    rows = list(all_inputs(q))
    queue = jnp.array([r[0] for r in rows])
    size = jnp.array([r[1] for r in rows])
    g = jnp.array([r[2] for r in rows])
    o = jnp.array([r[3] for r in rows])
    return rows, make_inputs(queue, size, g, o, q)


def crafted_near_ties(genomes, entries):
    """Copies of `genomes` (G, N_GENES) whose output bias puts the network's output
    pre-activation z (in float64) at 0 on the given table entries: near ties that float32
    evaluations may decide either way."""
    import jax
    import jax.numpy as jnp
    import numpy as np
    from cdmjax.mechanisms.network import unravel, ravel
    from cdmjax.mechanisms.table import table_inputs
    x = np.asarray(table_inputs(4).features(), np.float64)
    out = []
    for g, e in zip(genomes, entries):
        p = unravel(jnp.asarray(g))
        q = jax.tree_util.tree_map(lambda v: np.asarray(v, np.float64), p)["params"]
        h = 1 / (1 + np.exp(-(x[e] @ q["hidden"]["kernel"] + q["hidden"]["bias"])))
        p["params"]["output"]["bias"] = jnp.asarray([-(h @ q["output"]["kernel"][:, 0])], jnp.float32)
        out.append(np.asarray(ravel(p)))
    return np.stack(out)


def pytest_addoption(parser):
    parser.addoption("--compile-report", type=int, default=0, metavar="N",
                     help="after the run, list the N tests with the most XLA compile time (a maintainer's tool: "
                          "where the suite's time goes)")


_COMPILES: dict = {}  # test id -> [compiles, compile s, persistent-cache hits, trace and lowering s]
_NOW = {"test": "(collection)"}


def _compile_listener(event, duration, **_):
    row = _COMPILES.setdefault(_NOW["test"], [0, 0.0, 0, 0.0])
    if event == "/jax/core/compile/backend_compile_duration":  # a compile or a cache retrieval
        row[0] += 1
        row[1] += duration
    elif event == "/jax/compilation_cache/cache_retrieval_time_sec":
        row[2] += 1
    elif event in ("/jax/core/compile/jaxpr_trace_duration", "/jax/core/compile/jaxpr_to_mlir_module_duration"):
        row[3] += duration


def pytest_configure(config):
    if config.getoption("--compile-report"):
        import jax.monitoring

        jax.monitoring.register_event_duration_secs_listener(_compile_listener)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    _NOW["test"] = item.nodeid
    yield


def pytest_sessionfinish(session):
    if hasattr(session.config, "workerinput"):  # an xdist worker: hand its counts to the controller
        session.config.workeroutput["compiles"] = _COMPILES


def pytest_testnodedown(node, error):
    for test, row in getattr(node, "workeroutput", {}).get("compiles", {}).items():
        _COMPILES[test] = row


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    """A loud banner when the bit-for-bit checks did not run (another JAX than the one the
    goldens and fingerprints were made with): the suite then checks less than it says.
    With --compile-report N, the N tests with the most XLA compile time."""
    top = config.getoption("--compile-report", 0)
    if top and _COMPILES:
        rows = sorted(_COMPILES.items(), key=lambda kv: -kv[1][1])
        total = [sum(r[i] for _, r in rows) for i in range(4)]
        terminalreporter.write_sep("=", f"XLA compiles: {total[0]} ({total[2]} from the persistent cache), "
                                        f"{total[1]:.0f} s; tracing and lowering {total[3]:.0f} s")
        for test, (n, secs, hits, trace) in rows[:top]:
            terminalreporter.write_line(f"{secs:7.1f} s {n:5d} compiles {hits:4d} cached {trace:6.1f} s traced  {test}")
    skipped = terminalreporter.stats.get("skipped", [])
    reasons = sorted({str(r.longrepr[2]) if isinstance(r.longrepr, tuple) else str(r.longrepr) for r in skipped})
    unchecked = [r for r in reasons if "NOT CHECKED" in r]
    if unchecked:
        n = sum(1 for r in skipped if "NOT CHECKED" in str(r.longrepr))
        terminalreporter.write_sep("!", f"NOT CHECKED: {n} bit-for-bit tests skipped", red=True, bold=True)
        for reason in unchecked:
            terminalreporter.write_line(f"  {reason.removeprefix('Skipped: ')}", red=True)
        terminalreporter.write_line("  The goldens and fingerprints are tied to one JAX version (docs/testing.md).",
                                    red=True)


def cheap_fitness(evo):
    """Swap the swarm simulation out of an Evolution for a fixed function of the genomes,
    for tests of what the strategies do with a fitness, not of the fitness (the init then
    compiles in a fraction of a second instead of the whole evaluation)."""
    import jax.numpy as jnp

    evo._evaluate = lambda population, generation: jnp.tanh(population.sum(axis=-1))
    return evo
