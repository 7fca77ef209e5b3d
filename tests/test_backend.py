"""The backend seam (cdmjax/swarm/backend.py): each operation's CPU form gives its plain
form's bits, the plain policy (what a GPU runs) gives the CPU policy's outcomes, a step's
work is linear in the batch, and the kernel lowers for CUDA on a machine without one."""

import json
import os
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax import export

from cdmjax import mechanisms
from cdmjax.config import get_preset
from cdmjax.evolution.fitness import FitnessTask, environments, evaluate
from cdmjax.mechanisms.network import N_GENES
from cdmjax.perf import step_cost, step_inputs
from cdmjax.swarm import arena, backend, devices, simulator
from cdmjax.swarm.spatial import Spatial
from cdmjax.commands import fingerprint

P = get_preset("paper")
GPU = devices.Execution(block_size=None, shard=False, policy=backend.PLAIN)

# Where each operation's pair is checked bit for bit (besides the fingerprints below).
CHECKED_IN = {
    "shared": "test_backend.py::test_a_shared_value_is_its_function_in_either_form",
    "log1p": "test_backend.py::test_log1p_of_either_form_is_jnp_log1p",
    "wrap_angle": "test_motion.py::test_wrap_angle_is_the_float_remainder_bit_for_bit",
    "threefry": "test_rng.py::test_threefry_of_either_form_equals_the_primitive_bit_for_bit",
    "tiles": "test_motion.py::test_ground_sensor_bit_masks_and_gather_agree_with_direct_lookup",
    "nearest_hits": "test_motion.py::test_rays_traced_within_reach_read_what_all_pairs_read",
    "deliver_round": "test_messaging.py::test_a_round_with_the_cpu_forms_is_the_plain_round",
    "decisions": "test_simulator.py::test_decisions_of_the_deciding_robots_alone_are_the_dense_decisions",
}


def test_every_operation_with_a_backend_form_is_listed_and_checked():
    methods = {m for m in vars(backend.Forms) if not m.startswith("_") and callable(getattr(backend.Forms, m))}
    assert methods == set(backend.OPERATIONS) == set(CHECKED_IN)
    import importlib
    for where in CHECKED_IN.values():
        module, test = where.split("::")
        fn = getattr(importlib.import_module(module.removesuffix(".py")), test, None)
        assert callable(fn) and fn.__name__.startswith("test_"), where  # a test pytest collects


def test_the_policy_is_resolved_once_and_checked():
    assert backend.resolve("auto") == ("cpu" if jax.default_backend() == "cpu" else "plain")
    assert devices.Execution(policy="plain").resolved().policy == "plain"
    with pytest.raises(ValueError, match="unknown backend policy"):
        devices.Execution(policy="tpu-magic")
    assert backend.forms("plain", 3) is backend.PLAIN_FORMS


def test_the_forms_are_active_inside_use_alone():
    assert backend.active() is backend.PLAIN_FORMS  # outside any step
    with backend.use("cpu", 0) as outer:
        assert backend.active() is outer and outer.cpu
        with backend.use("plain"):
            assert backend.active() is backend.PLAIN_FORMS
        assert backend.active() is outer
    assert backend.active() is backend.PLAIN_FORMS
    with pytest.raises(RuntimeError), backend.use("cpu", 0):
        raise RuntimeError  # an error inside leaves the plain forms active
    assert backend.active() is backend.PLAIN_FORMS
    with pytest.raises(ValueError, match="unknown backend policy"), backend.use("tpu-magic"):
        pass


def test_no_function_of_the_model_takes_the_backend_as_an_argument():
    import ast

    from test_imports import ROOT
    offenders = []
    for path in (ROOT / "swarm").glob("*.py"):
        if path.stem in ("backend", "cpu"):
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.Lambda)):
                args = node.args.args + node.args.kwonlyargs + node.args.posonlyargs
                offenders += [f"{path.name}:{node.lineno} {a.arg}" for a in args if a.arg in ("forms", "live")]
    assert offenders == []


def test_a_shared_value_is_its_function_in_either_form():
    x = jnp.linspace(-3.0, 3.0, 64, dtype=jnp.float32).reshape(8, 8)
    fn = lambda a: (jnp.sin(a) * 2.0, (a > 0).astype(jnp.int32))  # noqa: E731
    pair = lambda a: (jnp.cos(a), a * a)  # noqa: E731
    for policy in backend.POLICIES:
        got = jax.jit(lambda a, t: backend.forms(policy, t).shared(lambda: fn(a)))(x, 0)
        got_pair = jax.jit(lambda a, t: backend.forms(policy, t).shared(lambda: pair(a), pair=True))(x, 0)
        for g, w in zip(got + got_pair, fn(x) + pair(x)):
            np.testing.assert_array_equal(np.asarray(g), np.asarray(w))
            assert g.dtype == w.dtype


def test_a_declared_shared_value_sees_its_arguments_as_the_plain_function_does(monkeypatch):
    monkeypatch.setattr(backend, "SHARED", dict(backend.SHARED))  # this test's declaration is not the step's
    seen = []

    @backend.shared(pair=True)
    def tiled(a, n, scale=2.0):  # n a count (a shape), scale a Python number: both stay what they are
        seen.append((type(n), type(scale)))
        return jnp.tile(a, n) * (scale / 3), jnp.tile(a, n) - scale

    assert backend.SHARED[f"{tiled.__module__}.{tiled.__qualname__}"] is tiled.__wrapped__
    x = jnp.arange(3.0, dtype=jnp.float32) + 0.1
    want = jax.jit(lambda a: tiled.__wrapped__(a, 2, scale=0.7))(x)
    for policy in backend.POLICIES:
        got = jax.jit(lambda a, t: _in(policy, t, lambda: tiled(a, 2, scale=0.7)))(x, 0)
        for g, w in zip(got, want):
            np.testing.assert_array_equal(np.asarray(g).view(np.uint32), np.asarray(w).view(np.uint32))
    assert set(seen) == {(int, float)}


def _in(policy, t, fn):
    with backend.use(policy, t):
        return fn()


def test_the_steps_shared_values_are_the_documented_six_and_the_step_reads_each(monkeypatch):
    import importlib
    assert sorted(backend.SHARED) == ["cdmjax.swarm.neighbours.cell_candidates", "cdmjax.swarm.rng.step_uniforms",
                                      "cdmjax.swarm.sensors.ground", "cdmjax.swarm.sensors.ray_directions",
                                      "cdmjax.swarm.sensors.robot_offsets", "cdmjax.swarm.spatial.within_range"]
    table = backend.__doc__
    for name in ("the step's uniforms", "the ground readings", "the robots within communication range",
                 "the rays' directions", "the rays' offsets to every robot", "a cell list's candidates"):
        assert name in table
    called = []
    for qualified in backend.SHARED:
        module, name = qualified.rsplit(".", 1)
        declared = getattr(importlib.import_module(module), name)
        monkeypatch.setattr(importlib.import_module(module), name,
                            lambda *a, _f=declared, _n=qualified, **k: called.append(_n) or _f(*a, **k))
    mech = mechanisms.get("hc2")
    p = get_preset("paper")
    for spatial in (Spatial("all_pairs"), Spatial("grid")):  # the cell list's candidates: the grid's
        args = jax.eval_shape(lambda: step_inputs(8, "hc2", "paper", spatial))
        jax.make_jaxpr(lambda s, t, st, m: simulator.step(s, t, st, m, mech, p.config, p.params, policy=backend.CPU,
                                                          spatial=spatial))(args[0], jnp.int32(0), *args[1:])
    assert set(called) == set(backend.SHARED)


def test_log1p_of_either_form_is_jnp_log1p():
    x = np.concatenate([np.random.default_rng(0).uniform(-1, 1, 10_000), [-1.0, -0.0, 0.0, 1e-30, -2.0]])
    x = jnp.asarray(x, jnp.float32)
    want = np.asarray(jax.jit(jnp.log1p)(x))
    for policy in backend.POLICIES:
        got = np.asarray(jax.jit(lambda a, t: backend.forms(policy, t).log1p(a))(x, 0))
        ok = np.asarray(x) >= -1  # below -1 (never evaluated: x = -u, u in [0, 1)) a NaN of either sign
        np.testing.assert_array_equal(got[ok].view(np.uint32), want[ok].view(np.uint32))
        assert np.isnan(got[~ok]).all() and np.isnan(want[~ok]).all()


STORED = json.loads(fingerprint.STORE.read_text())


@pytest.mark.skipif(jax.__version__ != STORED["environment"]["jax"],
                    reason=f"NOT CHECKED: fingerprints made with JAX {STORED['environment']['jax']}")
def test_the_plain_policy_gives_the_cpu_policys_fingerprints():
    """The GPU's policy, run on this CPU: the stored (CPU policy) hashes of a benchmark
    cell, a network's runs and an early-stopped VM, bit for bit."""
    old = devices.default_execution()
    devices.set_default_execution(devices.Execution(policy=backend.PLAIN))
    try:
        got = fingerprint.fingerprints(["outcome/hc2/paper/0.52", "outcome/ann/paper/0.52", "early_stop/vm/200"])
    finally:
        devices.set_default_execution(old)
    assert fingerprint.compare(got, STORED["cases"]) == []


@pytest.mark.parametrize("policy", backend.POLICIES)
def test_a_steps_work_is_linear_in_the_batch(policy):
    """XLA's cost analysis of one unblocked step (each conditional counted as its
    costliest branch): flops and bytes per run at 65536 runs within 5 % of those at 1024;
    and no trip to the host (perf.host_round_trips) in the compiled step."""
    small, large = (step_cost(b, "hc2", policy=policy) for b in (1024, 65536))
    for k in ("flops_per_run", "bytes_per_run"):
        assert small[k] > 0 and abs(large[k] / small[k] - 1) < 0.05, (k, small[k], large[k])
    assert small["host_round_trips"] == large["host_round_trips"] == 0


def test_host_round_trips_are_counted_in_compiled_code():
    # what the cost test's count would see: a Python callback inside a jitted function
    import numpy as np

    from cdmjax.perf import host_round_trips
    cb = jax.jit(lambda x: jax.pure_callback(lambda a: np.asarray(a) * 2, jax.ShapeDtypeStruct((3,), jnp.float32), x))
    assert host_round_trips(cb.lower(jnp.ones(3)).compile().as_text()) == 1
    assert host_round_trips(jax.jit(lambda x: x * 2).lower(jnp.ones(3)).compile().as_text()) == 0


def _conditionals(text: str) -> int:
    return len(re.findall(r"stablehlo\.(?:case|if)\b", text))


def test_the_plain_step_lowers_for_cuda_with_its_named_conditionals():
    mech = mechanisms.get("hc2")
    args = jax.eval_shape(lambda: step_inputs(256, "hc2"))
    fn = jax.jit(lambda s, t, st, m: simulator.step(s, t, st, m, mech, P.config, P.params, policy=backend.PLAIN))
    text = export.export(fn, platforms=("cuda",))(args[0], jax.ShapeDtypeStruct((), jnp.int32), *args[1:]).mlir_module()
    assert _conditionals(text) == len(backend.PLAIN_STEP_CONDITIONALS) == 2
    assert "custom_call" not in text
    cpu_text = jax.jit(lambda s, t, st, m: simulator.step(s, t, st, m, mech, P.config, P.params, policy=backend.CPU)
                       ).lower(args[0], jnp.int32(0), *args[1:]).as_text()
    assert _conditionals(cpu_text) > 2  # the CPU's forms add theirs


def test_the_cpu_step_keeps_every_once_after_xla_optimises_it(monkeypatch):
    """Each `cpu.once` (a shared value, and the CPU's other forms that store a value) is
    a conditional on the predicate t >= 0, which XLA must not fold (folded, its value is
    fused into every consumer again: the CPU's speed gone, the values the same). The
    optimised step holds exactly one conditional more per `once` traced than the same
    step with every `once` inline."""
    from cdmjax.swarm import cpu

    traced, once = [], cpu.once
    mech = mechanisms.get("hc2")
    args = step_inputs(8, "hc2")

    def conditionals():
        fn = jax.jit(lambda s, t, st, m: simulator.step(s, t, st, m, mech, P.config, P.params, policy=backend.CPU))
        return len(re.findall(r"\bconditional\(", fn.lower(args[0], jnp.int32(0), *args[1:]).compile().as_text()))

    monkeypatch.setattr(cpu, "once", lambda live, fn, *a: traced.append(fn) or once(live, fn, *a))
    kept = conditionals()
    monkeypatch.setattr(cpu, "once", lambda live, fn, *a: fn(*a))
    inline = conditionals()
    assert len(traced) >= 8 and kept - inline == len(traced), (kept, inline, len(traced))


def test_the_grid_adds_its_named_conditionals_to_the_plain_step():
    mech = mechanisms.get("hc2")
    grid = Spatial("grid")
    args = jax.eval_shape(lambda: step_inputs(8, "hc2", "paper", grid))
    fn = jax.jit(lambda s, t, st, m: simulator.step(s, t, st, m, mech, P.config, P.params, policy=backend.PLAIN,
                                                    spatial=grid))
    text = export.export(fn, platforms=("cuda",))(args[0], jax.ShapeDtypeStruct((), jnp.int32), *args[1:]).mlir_module()
    # no fallback: a run whose lists overflow runs again, outside the step (spatial.py)
    assert _conditionals(text) == len(backend.PLAIN_STEP_CONDITIONALS) + len(backend.PLAIN_GRID_CONDITIONALS) == 3


def test_the_benchmark_rollout_and_the_fitness_evaluation_lower_for_cuda():
    b = 4096
    settings, keys = jax.eval_shape(lambda: (arena.make_settings(jax.random.PRNGKey(0), b, 0.52, P.config, P.params),
                                             jax.random.split(jax.random.PRNGKey(1), b)))
    bench = jax.jit(lambda s, k: simulator.simulate(mechanisms.get("hc2"), s, k, P.config, P.params, 400.0,
                                                    early_stop=True, execution=GPU))
    exported = export.export(bench, platforms=("cuda",))(settings, keys)
    assert exported.platforms == ("cuda",) and "custom_call" not in exported.mlir_module()
    task = FitnessTask(patterns=3, rho=0.25, duration=200.0)
    s2, k2 = jax.eval_shape(lambda: environments(jax.random.PRNGKey(2), task, P.config, P.params))
    genomes = jax.ShapeDtypeStruct((50, N_GENES), jnp.float32)
    fit = jax.jit(lambda g, s, k: evaluate(g, s, k, task, P.config, P.params, GPU))
    exported = export.export(fit, platforms=("cuda",))(genomes, s2, k2)
    assert exported.out_avals[0].shape == (50,) and "custom_call" not in exported.mlir_module()


@pytest.mark.plain_backend
def test_a_test_marked_plain_backend_runs_the_plain_forms_in_process_and_in_the_commands():
    assert devices.default_execution().resolved().policy == backend.PLAIN
    assert devices.Execution.from_env().resolved().policy == backend.PLAIN  # what a command sets at start


def test_an_unmarked_test_runs_the_devices_own_forms():
    own = backend.CPU if jax.default_backend() == "cpu" else backend.PLAIN
    expected = os.environ.get("CDMJAX_POLICY", "").strip() or own  # or the forms a user exported
    assert devices.default_execution().resolved().policy == expected
