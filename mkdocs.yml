# The documentation site: the guides in docs/*.md and an API reference rendered from the
# numpydoc docstrings (mkdocstrings + griffe).  Built strictly (warnings are errors) by
# tests/test_reference_site.py:  pip install -e ".[docs]" && mkdocs build --strict
site_name: dynsurf
site_description: Adaptive neural dynamic surface control, reproduced faithfully and run fast
docs_dir: docs
site_dir: site
theme:
  name: readthedocs
  navigation_depth: 3
strict: true
validation:
  nav:
    omitted_files: info
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: info
    unrecognized_links: info
markdown_extensions:
  - toc:
      permalink: true
  - tables
  - fenced_code
  - admonition
plugins:
  - search
  - autorefs
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            extensions:
              - tools/griffe_sphinx_roles.py:SphinxRoles
            docstring_style: numpy
            docstring_section_style: table
            show_source: false
            show_root_heading: true
            show_root_full_path: false
            show_signature_annotations: true
            separate_signature: true
            merge_init_into_class: true
            members_order: source
            filters: ["!^_"]
            heading_level: 2
nav:
  - Home: index.md
  - Guides:
      - Scenarios: scenarios.md
      - Plants and actuators: plants.md
      - Reproduction of the papers: reproduction.md
      - Sweeps: sweeps.md
      - Tuning: tuning.md
      - Calibration: calibration.md
      - Real time: realtime.md
      - Gymnasium: gymnasium.md
      - Interoperability: interop.md
      - Performance: performance.md
      - Testing: testing.md
      - Architecture: architecture.md
  - Reference:
      - Scenario parameters: reference/parameters.md
      - Recorded signals: reference/signals.md
  - API:
      - dynsurf: api/index.md
      - dynsurf.scenarios: api/scenarios.md
      - dynsurf.results: api/results.md
      - dynsurf.engine: api/engine.md
      - dynsurf.sweeps: api/sweeps.md
      - dynsurf.tuning: api/tuning.md
      - dynsurf.metrics: api/metrics.md
      - dynsurf.plots: api/plots.md
      - dynsurf.interop: api/interop.md
      - dynsurf.envs: api/envs.md
