site_name: nurbs-env
site_description: NURBS path planning for the KUKA KR15 as a black-box and Gymnasium benchmark
docs_dir: docs
strict: true
# the scripts beside the pages: the hooks and the benchmarks page's generator
exclude_docs: |
  *.py
hooks:
  - docs/hooks.py
theme:
  name: mkdocs
nav:
  - Home: index.md
  - Installation: installation.md
  - Modelling notes: modelling.md
  - Benchmarks: benchmarks.md
  - RL baselines: rl-baselines.md
  - Comparison studies: comparison-studies.md
  - Studies on a cluster: clusters.md
  - Other frameworks: integrations.md
  - API reference: api.md
  - Changelog: changelog.md
markdown_extensions:
  - toc:
      permalink: true
  - admonition
  - tables
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            heading_level: 2
            merge_init_into_class: true
            filters: ["!^_"]
            docstring_options:
              # the docstrings document grouped parameters ("dim, bounds: ...") and state types in
              # words; griffe's per-parameter checks would fail the strict build on those
              warn_unknown_params: false
              warn_missing_types: false
              warnings: false
validation:
  links:
    not_found: warn
    anchors: warn
