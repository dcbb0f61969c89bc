# The reference of crane-hinf: `make docs` builds it into build/docs with --strict
# (any warning fails: a broken link, a docstring griffe cannot parse).
site_name: crane-hinf
docs_dir: docs
site_dir: build/docs
repo_url: ""
nav:
  - Home: index.md
  - Architecture: architecture.md
  - Derivation and cross-check: derivation.md
  - Controller: controller.md
  - Filter: filter.md
  - Offset-free tracking: offset-free.md
  - References and cables: references-and-cables.md
  - Motion planner: planner.md
  - Experiments (sim): experiments.md
  - Baselines (compare): baselines.md
  - Sweeps: sweeps.md
  - Command line: cli.md
  - Configuration keys: config.md
  - C library: c-library.md
  - Speed: speed.md
  - Tests: tests.md
  - Reliability: reliability.md
  - Limitations: limitations.md
  - Python API: api.md
theme:
  name: mkdocs
validation:
  links:
    not_found: warn
    absolute_links: warn
    unrecognized_links: warn
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            members_order: source
            filters: ["!^_"]
