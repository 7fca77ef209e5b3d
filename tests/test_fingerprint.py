"""The kernel's fingerprints: a subset of the fixed arrays of `experiments.fingerprint`
must hash as stored (the whole set: `python -m experiments.fingerprint --check`)."""

import json

import jax
import numpy as np
import pytest

from cdmjax.commands import fingerprint

STORED = json.loads(fingerprint.STORE.read_text())
# only the test that compares hashes needs the JAX the fingerprints were made on; the
# others check the store and the digest, which hold on any version
bit_for_bit = pytest.mark.skipif(
    jax.__version__ != STORED["environment"]["jax"],
    reason=f"NOT CHECKED: fingerprints made with JAX {STORED['environment']['jax']}, this is {jax.__version__}")


@bit_for_bit
def test_the_quick_subset_hashes_as_stored():
    got = fingerprint.fingerprints(fingerprint.QUICK)
    assert fingerprint.compare(got, STORED["cases"]) == []


def test_every_case_is_stored_and_a_changed_array_is_named():
    assert set(fingerprint.cases()) == set(STORED["cases"])
    case = fingerprint.QUICK[0]
    arrays = dict(STORED["cases"][case])
    arrays["exit"] = fingerprint.digest(np.zeros(3, bool))
    assert fingerprint.compare({case: arrays}, STORED["cases"]) == [f"{case}: exit"]
    assert fingerprint.compare({"nope": {}}, STORED["cases"]) == ["nope: not stored"]


def test_the_digest_sees_dtype_shape_and_nan_bits():
    a = np.array([1.0, np.nan], np.float32)
    assert fingerprint.digest(a) == fingerprint.digest(a.copy())
    assert fingerprint.digest(a) != fingerprint.digest(a.astype(np.float64))
    assert fingerprint.digest(a) != fingerprint.digest(a.reshape(2, 1))
    assert fingerprint.digest(np.zeros(2, np.int32)) != fingerprint.digest(np.zeros(2, np.uint32))


def test_write_stores_only_the_default_search_of_every_case(tmp_path, capsys):
    store = tmp_path / "f.json"
    for extra in (["--subset", "quick"], ["--neighbours", "grid"]):
        assert fingerprint.main(["--write", "--store", str(store)] + extra) == 2
        assert "--write stores every case" in capsys.readouterr().err
    assert not store.exists()
    assert fingerprint.main(["--list"]) == 0 and "robots/vm/100" in capsys.readouterr().out.split()
