site_name: lakejax
site_description: Monte Carlo Tree Search and tabular RL on FrozenLake in pure JAX
docs_dir: docs
site_dir: site
# The page generator and the results runner live beside the pages they write; they are not part
# of the site.
exclude_docs: |
  build_experiment_pages.py
  results.py

theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          options:
            docstring_style: google
            # lakejax's docstrings give shapes in the text and group arguments ("agent, env: as
            # in train"); griffe would warn about both.
            docstring_options:
              warn_unknown_params: false
              warn_missing_types: false
            show_source: false
            show_root_heading: true
            members_order: source
            show_signature_annotations: false

validation:
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

nav:
  - Getting started: index.md
  - The environment: environment.md
  - The agents: agents.md
  - Runs, sweeps, devices and hosts: runs.md
  - Studies:
      - studies.md
      - studies_precision.md
  - What the studies found: findings.md
  - Experiments:
      - experiments/index.md
      - experiments/paper.md
      - experiments/ablate_c.md
      - experiments/ablate_simulations.md
      - experiments/epsilon_schedules.md
      - experiments/exploration.md
      - experiments/planners.md
      - experiments/random_maps.md
      - experiments/thts.md
  - Speed: speed.md
  - gymnasium and gymnax: gymnasium_gymnax.md
  - API reference:
      - api/index.md
      - api/env.md
      - api/solve.md
      - api/agents.md
      - api/runs.md
      - api/study.md
      - api/stats_plots.md
      - api/adapters.md
