import os

os.environ.setdefault("JAX_PLATFORMS", "cpu")

import pytest  # noqa: E402

from cdmjax.config import get_preset  # noqa: E402


@pytest.fixture(scope="session")
def preset():
    return get_preset("paper")
