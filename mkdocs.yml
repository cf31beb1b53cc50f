site_name: hiform
site_description: Distributed control of hierarchical formations of quadcopter drones (SMC-PD and LQR-I)
docs_dir: docs
strict: true
# docs/README.md is the folder's index for browsing the repository; the site's home is index.md.
exclude_docs: |
  README.md
  hooks/
hooks:
  - docs/hooks/sphinx_roles.py
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
# Offline: no Google fonts, no CDN plugins, no repository link fetched at build time.
theme:
  name: material
  font: false
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
  palette:
    scheme: default
markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            heading_level: 2
            filters: ["!^_"]
            show_submodules: false
            merge_init_into_class: true
            show_signature_annotations: false
            separate_signature: true
nav:
  - Home: index.md
  - User guide:
      - Getting started: guide/getting-started.md
      - The paper reproduction: guide/reproduction.md
      - Running flights: guide/running.md
      - "One run, described once: RunSpec": runspec.md
      - Formations: guide/formations.md
      - Networked control:
          - Running it: guide/networked.md
          - The model: networked-control.md
      - Outcomes: outcome.md
      - Flight conditions: conditions.md
      - "Studies: sweeps and tuning": guide/studies.md
      - "The distributed runtime (hiform fly)": guide/runtime.md
      - "Logging and viewing: MCAP, Rerun": logging.md
      - Paper notes: paper-notes.md
      - SMC-PD calibration: tune/smc-calibration.md
  - Architecture: architecture.md
  - API reference:
      - hiform: api/hiform.md
      - "Model: dynamics, parameters, references, cases": api/model.md
      - hiform.control: api/control.md
      - hiform.formation: api/formation.md
      - hiform.metrics: api/metrics.md
      - hiform.network: api/network.md
      - hiform.conditions: api/conditions.md
      - hiform.engine: api/engine.md
      - hiform.studies: api/studies.md
      - hiform.runtime: api/runtime.md
      - hiform.paper: api/paper.md
  - Benchmarks: benchmarks.md
