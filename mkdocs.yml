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
  # Equations: $...$ inline and $$...$$ display, written in TeX. Generic mode leaves the
  # TeX in <span|div class="arithmatex"> for a browser-side renderer instead of emitting
  # MathJax-specific markup.
  - pymdownx.arithmatex:
      generic: true

# KaTeX renders those equations in the browser (docs/javascripts/katex.js renders only the
# arithmatex elements). KaTeX rather than MathJax: one small script, synchronous layout, and
# it covers the TeX these pages use. Its script, style sheet and fonts (woff2, which every
# current browser reads) ship with the site, from the npm package katex 0.19.1 (MIT,
# docs/vendor/katex-0.19.1/LICENSE), so that the pages read offline: on a cluster or a
# laptop in the field, neither the build nor a reader needs a network.
extra_javascript:
  - javascripts/katex.js
  - vendor/katex-0.19.1/katex.min.js
  - vendor/katex-0.19.1/contrib/auto-render.min.js

extra_css:
  - vendor/katex-0.19.1/katex.min.css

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
  - Aerodynamics and wind: aerodynamics.md
  - Thrust vector control: control.md
  - Verification: verification.md
  - Architecture: architecture.md
  - Benchmarks: benchmarks.md
  - API reference: api.md

validation:
  links:
    anchors: warn
