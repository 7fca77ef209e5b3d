import jax
import numpy as np

from cdmjax.swarm.numerics import sincos


def test_sincos_matches_float64_to_float32_accuracy():
    x = np.concatenate([np.linspace(-100, 100, 400_001), [0.0, np.pi / 2, -np.pi, np.pi, 1e-8]]).astype(np.float32)
    s, c = jax.jit(sincos)(x)
    xs = x.astype(np.float64)
    assert np.max(np.abs(np.asarray(s) - np.sin(xs))) < 2e-7
    assert np.max(np.abs(np.asarray(c) - np.cos(xs))) < 2e-7
    assert np.all(np.asarray(c)[x == 0] == 1.0) and np.all(np.asarray(s)[x == 0] == 0.0)
