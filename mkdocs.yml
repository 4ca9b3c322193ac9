site_name: torchrl_delay
site_description: Random observation and action delays, and the conservative agent, for TorchRL
docs_dir: docs
strict: true
theme:
  name: material
  features: [navigation.sections, content.code.copy]
hooks:
  - hooks/docs_hooks.py
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            docstring_options:
              warn_unknown_params: false
              warn_missing_types: false
            show_source: false
            members_order: source
            show_root_heading: true
            heading_level: 2
            filters: ["!^_"]
not_in_nav: |
  benchmarks/results/*.md
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - The timing contract: transforms.md
  - Your own loop: own-loop.md
  - Training and configs: training.md
  - Agents: agents.md
  - Your own agent: plugins.md
  - Benchmarks and findings: benchmarks.md
  - The report (BENCHMARKS.md): BENCHMARKS.md
  - Across a real network: network.md
  - The theory, checked: theory.md
  - Speed: speed.md
  - Design notes: design.md
  - Development: development.md
  - For TorchRL reviewers: upstream.md
  - API reference:
      - Transforms and delays: reference/transforms.md
      - Agents and learners: reference/learners.md
      - Losses: reference/objectives.md
      - Training: reference/training.md
      - Network link: reference/network.md
      - Theory: reference/theory.md
