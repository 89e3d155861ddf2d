# The documentation site: `make docs` writes the generated pages (tools/gen_docs.py) and runs
# `mkdocs build --strict` (the docs extra: pip install 'rlgrad[docs]'); `mkdocs serve` shows it.
site_name: rlgrad
site_description: A command-line experiment runner for policy-gradient reinforcement learning
docs_dir: docs
site_dir: site

theme:
  name: material
  features:
    - navigation.sections
    - navigation.indexes
    - navigation.top
    - content.code.copy
    - search.highlight

# Every page under docs/algorithms/ joins the Algorithms section (a new algorithm's page needs no
# edit here); the build stops, naming the command, if the generated results page is missing.
hooks:
  - tools/mkdocs_hooks.py

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.inlinehilite
  - pymdownx.arithmatex:
      generic: true

extra_javascript:
  - javascripts/mathjax.js
  - https://unpkg.com/mathjax@3/es5/tex-mml-chtml.js

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Concepts:
      - concepts/composition.md
      - concepts/run-directory.md
      - concepts/process-layouts.md
      - concepts/resume.md
      - concepts/determinism.md
      - concepts/errors.md
  - Algorithms:
      - algorithms/index.md   # the hook lists every page of docs/algorithms/ here
  - Recurrent policies: recurrent.md
  - Image observations: images.md
  - Environments and presets: environments.md
  - Evaluate, report, export: commands.md
  - Tracking and sweeps:
      - tracking.md
      - sweeps.md
  - Configuration reference: configuration.md
  - Benchmarks:
      - How they run: benchmarks/index.md
      - Results: benchmarks/results/index.md
  - Development: development.md
