import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.extend.random import threefry_2x32
from scipy import stats

from cdmjax.swarm import backend, numerics, rng


def under(policy, fn):
    """`fn` traced with the forms of `policy` active (as the step traces the model)."""
    def traced(*args):
        with backend.use(policy, 0):
            return fn(*args)
    return traced


def test_bits_are_threefry_of_step_and_robot():
    key = jax.random.PRNGKey(3)
    with backend.use("cpu", 0):
        b1, b2 = rng._hash(key, 7, 0, 5)
    counts = jnp.concatenate([jnp.full(5, 7, jnp.uint32), jnp.arange(5, dtype=jnp.uint32)])
    np.testing.assert_array_equal(np.concatenate([b1, b2]), np.asarray(threefry_2x32((key[0], key[1]), counts)))


def test_a_run_draws_the_same_numbers_alone_or_in_a_batch():
    for keys in (jax.random.split(jax.random.PRNGKey(1), 6), jax.random.split(jax.random.key(1), 6)):
        u, v = rng.step_uniforms(keys, 11, 20)
        m = rng.step_mechanism_keys(keys, 11, 20)
        assert u.shape == v.shape == (20, 6) and m.shape == (20, 6, 2)
        for b in range(6):
            ub, vb = rng.step_uniforms(keys[b], 11, 20)
            np.testing.assert_array_equal(u[:, b], ub)
            np.testing.assert_array_equal(v[:, b], vb)
            np.testing.assert_array_equal(m[:, b], rng.step_mechanism_keys(keys[b], 11, 20))


def test_uniforms_are_uniform_and_independent_across_steps_and_streams():
    key = jax.random.PRNGKey(0)
    u = np.stack([np.concatenate(rng.step_uniforms(key, t, 20)) for t in range(2000)])  # (T, 40)
    assert u.min() >= 0.0 and u.max() < 1.0
    assert stats.kstest(u.ravel(), "uniform").pvalue > 1e-3
    assert abs(np.corrcoef(u[:-1].ravel(), u[1:].ravel())[0, 1]) < 0.01  # step t vs t + 1
    assert abs(np.corrcoef(u[:, :20].ravel(), u[:, 20:].ravel())[0, 1]) < 0.01  # motion vs decision
    mech = np.asarray(rng.step_mechanism_keys(key, 5, 20))
    assert len({tuple(k) for k in mech}) == 20


@pytest.mark.parametrize("policy", backend.POLICIES)
def test_threefry_of_either_form_equals_the_primitive_bit_for_bit(policy):
    from jax.extend.random import threefry2x32_p
    words = np.random.default_rng(0).integers(0, 2**32, (4, 50_000), dtype=np.uint32)
    words[:, :4] = [[0, 2**32 - 1, 0, 1]] * 4  # edge words
    want = threefry2x32_p.bind(*map(jnp.asarray, words))
    got = jax.jit(under(policy, rng.threefry2x32))(*words)
    for w, g in zip(want, got):
        np.testing.assert_array_equal(np.asarray(w), np.asarray(g))


def test_uniform_of_a_key_is_jax_random_uniform_bit_for_bit():
    keys = jnp.asarray(np.random.default_rng(1).integers(0, 2**32, (50_000, 2), dtype=np.uint32))
    want = np.asarray(jax.vmap(jax.random.uniform)(keys)).view(np.uint32)
    np.testing.assert_array_equal(np.asarray(jax.vmap(numerics.uniform)(keys)).view(np.uint32), want)


@pytest.mark.parametrize("policy", backend.POLICIES)
def test_exponential_uses_log1p_exactly_and_keeps_its_nans(policy):
    u = np.concatenate([np.random.default_rng(2).random(20_000, dtype=np.float32), [0.0, np.nextafter(1, 0)]])
    got = np.asarray(jax.jit(under(policy, rng.exponential))(jnp.asarray(u, jnp.float32), 10.0))
    want = np.asarray(jax.jit(lambda u: -10.0 * jnp.log1p(-u))(jnp.asarray(u, jnp.float32)))
    np.testing.assert_array_equal(got.view(np.uint32), want.view(np.uint32))
    nan = jax.jit(under(policy, lambda u: rng.exponential(u, 1.0)))(jnp.asarray([2.0, 0.5], jnp.float32))
    assert np.isnan(np.asarray(nan)[0])


def test_mechanism_words_at_some_robots_are_those_of_every_robot():
    keys = jax.random.split(jax.random.PRNGKey(4), 6)
    every = np.asarray(rng.step_mechanism_words(keys, 9, 20))  # (2, 20, 6)
    robot, swarm = jnp.asarray([0, 19, 7, 7]), jnp.asarray([5, 0, 2, 3])
    np.testing.assert_array_equal(np.asarray(rng.mechanism_words_at(keys, 9, robot, swarm)), every[:, robot, swarm])
