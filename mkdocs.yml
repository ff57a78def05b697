# The documentation site: the docs/ pages and an API reference built from the docstrings
# (mkdocstrings, numpy style). Build: pip install -e '.[docs]' && mkdocs build --strict
site_name: calgraph
site_description: Optimisation-centric calibration and estimation for robotics, on GTSAM factor graphs
docs_dir: docs
site_dir: site
strict: true
hooks:
  - docs/api/hooks.py
exclude_docs: |
  api/hooks.py
theme:
  name: mkdocs
  navigation_depth: 3
nav:
  - Home: index.md
  - Tutorial (pose graphs): tutorial_posegraph.md
  - Formats: formats.md
  - Guides:
      - Batch runs: batch.md
      - Hand/eye from images: handeye_images.md
      - Next hand/eye stations: handeye_plan.md
      - Hostile input and faults: robustness.md
      - Benchmarks: benchmarks.md
  - API reference:
      - The calgraph package: api/index.md
      - Pose graphs: api/posegraph.md
      - Hand/eye: api/handeye.md
      - Map integration: api/mapmerge.md
      - Planning: api/planning.md
      - Perception: api/perception.md
      - Datasets: api/datasets.md
      - State, recordings, jobs: api/state.md
      - Geometry, robust kernels: api/geometry.md
      - Errors, files, schemas: api/errors.md
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
markdown_extensions:
  - toc:
      permalink: true
  - admonition
  - tables
  - fenced_code
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: ["."]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            show_root_full_path: false
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            filters: ["!^_"]
            heading_level: 2
            merge_init_into_class: true
