site_name: jaxplate
site_description: Differentiable flutter analysis of plates and shallow shells in moving fluid, in JAX.
docs_dir: docs
site_dir: site
# file:// pages link to each other as name.html (the browser test opens them so)
use_directory_urls: false
strict: true
exclude_docs: |
  *.py
hooks:
  - docs/hooks.py

theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
  palette:
    primary: indigo

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.arithmatex:
      generic: true

plugins:
  - search
  - autorefs
  - mkdocs-jupyter:
      execute: false
      include_source: true
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: null
            show_root_heading: true
            show_root_full_path: false
            show_source: false
            show_bases: false
            members_order: source
            heading_level: 3
            filters: ["!^_"]
            show_signature_annotations: false
            separate_signature: true

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - The model and its assumptions: model.md
  - The seed plate: seed-plate.md
  - Accuracy and convergence: accuracy.md
  - Piston theory and self-sustained vibrations: piston.md
  - Design studies: design-studies.md
  - Command line and scenes: cli.md
  - Notebooks:
      - The seed plate end to end: notebooks/seed_plate.ipynb
      - Self-sustained vibrations: notebooks/self_sustained_vibrations.ipynb
      - Flutter-margin optimization: notebooks/flutter_margin_optimization.ipynb
      - A design sweep: notebooks/design_sweep.ipynb
  - API reference:
      - Plates, fluids and models: api/models.md
      - Linear stability and critical points: api/linear.md
      - Nonlinear analyses: api/nonlinear.md
      - Sweeps and optimization: api/studies.md
      - Results, scenes and caches: api/results.md
  - Benchmarks:
      - Overview: benchmarks/index.md
      - Kernel integrals: benchmarks/kernel.md
      - Run time against error: benchmarks/frontier.md
      - Default job: benchmarks/default_job.md
      - One critical point: benchmarks/critical_core.md
      - Newton against bisection: benchmarks/critical.md
      - Against panels: benchmarks/peer_panels.md
      - Stability maps: benchmarks/stability_map.md
      - Limit cycles: benchmarks/limit_cycle.md
      - Floquet accuracy: benchmarks/floquet_accuracy.md
      - von Karman terms: benchmarks/vonkarman.md
      - Time integration: benchmarks/integration.md
      - Sweeps: benchmarks/sweep.md
      - Optimization: benchmarks/optimize.md
      - Self-sustained vibrations: benchmarks/self_sustained.md
      - Master pairs: benchmarks/manifold_masters.md
      - Manifold predictions: benchmarks/manifold_prediction.md
      - Linear convergence: benchmarks/convergence_linear.md
      - float32: benchmarks/float32.md
