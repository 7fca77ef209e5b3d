# The documentation site: `mkdocs build --strict` (a broken link, a missing page or a
# failed API reference fails the build); .ci/run builds it. MkDocs with mkdocs-material
# and mkdocstrings: the pages stay plain Markdown that reads on GitHub as well as on the
# site, and the API reference comes from the docstrings without a second markup (reST).
site_name: cdmjax
site_description: Collective decision-making in robot swarms, simulated and evolved in JAX
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features: [navigation.sections, navigation.top, content.code.copy]
exclude_docs: |
  hooks/
  results/**/*.npz
  results/**/*.gz
  results/**/*.pdf
  results/**/*.tex
  results/**/*.html
  results/**/*.py
not_in_nav: |
  results/**
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
hooks:
  - docs/hooks/site.py
markdown_extensions:
  - tables
  - admonition
  - toc:
      permalink: true
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: null
            show_source: false
            show_root_heading: true
            members_order: source
            filters: ["!^_"]
            show_if_no_docstring: false
            heading_level: 2
  - mkdocs-jupyter:
      execute: !ENV [CDMJAX_DOCS_EXECUTE, true]
      include_source: true
      allow_errors: false
      cache: false   # outputs depend on the package, not only on the notebook
nav:
  - Home: index.md
  - User guide:
      - Install and quick start: guide.md
      - Reproduce the paper: reproduce.md
      - Your own rule: rules.md
      - Evolution: evolution.md
      - Commands, statistics and tests between cells: commands.md
      - Sweeps and replays: sweeps-and-replays.md
      - Devices and clusters: devices.md
  - Notebooks:
      - Quick start: notebooks/01_quickstart.ipynb
      - A new rule: notebooks/02_new_rule.ipynb
      - Evolve: notebooks/03_evolve.ipynb
      - SHAP: notebooks/04_shap.ipynb
  - The model:
      - Model: model.md
      - Fidelity: fidelity.md
  - Results and beyond the paper: results.md
  - Performance:
      - Current figures: performance.md
      - Levers measured: performance-history.md
  - Reference:
      - Commands (CLI): reference/cli.md
      - API: reference/api.md
      - Stored results: reference/results.md
  - Testing: testing.md
  - Limitations: limitations.md
  - Changelog: changelog.md
