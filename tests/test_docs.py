"""The documentation site builds in strict mode and its pages open in a headless browser."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).parent.parent


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    """The site built strictly, its notebooks unrun (the full build runs them: .ci/run)."""
    pytest.importorskip("mkdocs", reason="the docs extra is not installed (pip install -e '.[docs]')")
    out = tmp_path_factory.mktemp("site")
    env = dict(os.environ, CDMJAX_DOCS_EXECUTE="false", NO_MKDOCS_2_WARNING="1")
    r = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-d", str(out)], cwd=ROOT, env=env,
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    return out


def test_the_generated_references_hold_every_command_module_and_results_folder(site):
    from cdmjax import cli

    page = (site / "reference" / "cli" / "index.html").read_text()
    for name in [*cli.USER_COMMANDS, *cli.MAINTAINER_COMMANDS]:
        assert f"usage: cdmjax {name}" in page, name
    api = (site / "reference" / "api" / "index.html").read_text()
    for module in ("cdmjax.swarm.simulator", "cdmjax.mechanisms.hand_coded", "cdmjax.evolution.loop",
                   "cdmjax.metrics", "cdmjax.analysis.shap_analysis"):
        assert f'id="{module}"' in api, module
    assert "run_cell" in api and "DecisionInputs" in api
    results = (site / "reference" / "results" / "index.html").read_text()
    for folder in (ROOT / "docs" / "results").iterdir():
        if folder.is_dir():
            assert f'id="{folder.name}"' in results, folder.name
    for nb in (ROOT / "notebooks").glob("*.ipynb"):
        assert (site / "notebooks" / nb.stem / "index.html").exists(), nb.name


def test_the_start_page_opens_in_a_headless_browser(site, chromium, tmp_path):
    cmd = [*chromium, f"--user-data-dir={tmp_path / 'profile'}", "--dump-dom", (site / "index.html").as_uri()]
    dom = subprocess.run(cmd, capture_output=True, text=True, timeout=120).stdout
    assert "<title>cdmjax</title>" in dom, dom[-2000:]
    for text in ("Reproduce the paper", "Learning from Evolution", "Commands (CLI)", "Stored results"):
        assert text in dom, text
    assert 'class="md-search' in dom  # the theme's scripts ran: search box rendered
