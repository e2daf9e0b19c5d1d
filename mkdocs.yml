site_name: rocket_jax
site_description: Nozzle random side loads on a variable-mass 6-DOF sounding rocket, in JAX
docs_dir: docs
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - toc.follow
    - content.code.copy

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
            heading_level: 3

markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - toc:
      permalink: true

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Commands:
      - simulate: commands/simulate.md
      - ensemble: commands/ensemble.md
      - paper: commands/paper.md
      - design: commands/design.md
      - params and config: commands/params-and-config.md
  - Compilation cache: compile-cache.md
  - Dispersion Monte Carlo: dispersion.md
  - Running on a cluster: distributed.md
  - Output formats: output-formats.md
  - Model: model.md
  - Verification: verification.md
  - Benchmarks: benchmarks.md
  - API reference: api.md

validation:
  links:
    anchors: warn
