# The documentation site: `make docs` builds it into site/ (and runs the tutorials);
# `tests/test_docs.py` builds it in strict mode (a broken link or reference fails).
# Adding a page is one line in `nav`.
site_name: pamarm
site_description: Pneumatic artificial-muscle arm with a magnetorheological brake (Tomori, Midorikawa, Nakamura 2013)
docs_dir: docs
site_dir: site
strict: true
use_directory_urls: false
exclude_docs: |
  hooks.py
  make_*.py
  *.nbi
  *.nbc

theme:
  name: material
  font: false            # no web fonts: the site builds and reads offline
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight

hooks:
  - docs/hooks.py

plugins:
  - search
  - mkdocs-jupyter:
      execute: !ENV [PAMARM_DOCS_EXECUTE, false]
      allow_errors: false
      include_source: true
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: sphinx
            show_source: false
            show_root_heading: true
            heading_level: 2
            members_order: source
            separate_signature: true
            show_signature_annotations: true

markdown_extensions:
  - tables
  - admonition
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight

validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    unrecognized_links: warn

nav:
  - Home: index.md
  - Getting started: getting_started.md
  - Tutorials:
      - Reproduce the paper: tutorials/reproduce_paper.ipynb
      - Compare brake laws: tutorials/compare_laws.ipynb
      - Sweeps and Monte Carlo: tutorials/sweep_monte_carlo.ipynb
  - The model:
      - Overview: model.md
      - Model specification: model_spec.md
      - Muscle models: muscles.md
      - "Rig: tomori2013": rigs/tomori2013.md
      - "Rig: festo_dmsp20": rigs/festo_dmsp20.md
      - "Rig: mckibben_lab": rigs/mckibben_lab.md
  - Studies:
      - Reproducing the paper: reproduce.md
      - Brake laws: laws.md
      - Sweeps and Monte Carlo: sweeps.md
      - The interactive explorer: explore.md
      - Gymnasium environments: envs.md
      - python-control models: control.md
  - Commands:
      - The command line: cli.md
      - Command reference: reference/commands.md
  - On the rig:
      - The real-time runtime: runtime.md
      - Fitting the model to your rig: identify.md
      - Serial protocol: serial_protocol.md
  - Files:
      - File formats: formats.md
      - Files and limits: files_and_limits.md
  - Verification and performance:
      - Verification: verification.md
      - Performance: performance.md
      - Benchmarks: benchmarks.md
  - Python API: reference/api.md
  - Changelog: changelog.md
