# The documentation site: `mkdocs build --strict` (the docs extra: pip install -e '.[docs]').
# Builds offline: no plugin fetches anything (material's privacy and social plugins are not enabled).
site_name: monsterpp
site_description: MonSter++, RT-MonSter++ and MonSter++ MVS in PyTorch
docs_dir: docs
site_dir: build/site
strict: true
use_directory_urls: false
exclude_docs: |
  hooks/

theme:
  name: material
  font: false            # no Google Fonts request: system fonts only
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight
  palette:
    - scheme: default
      toggle: {icon: material/weather-night, name: Dark mode}
    - scheme: slate
      toggle: {icon: material/weather-sunny, name: Light mode}

hooks:
  - docs/hooks/cli_reference.py     # the command-line reference, from monsterpp.cli.build_parser()
  - docs/hooks/package_layout.py    # the package layout on the development page, from src/monsterpp/

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: google
            docstring_options:
              warn_unknown_params: false   # "left, right:" documents two parameters in one entry
              warn_missing_types: false    # the types are in the signatures
            show_root_heading: true
            show_root_full_path: true
            show_source: false
            show_bases: true
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            heading_level: 2
            filters: ["!^_"]
            merge_init_into_class: true

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.details

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

nav:
  - Home: index.md
  - Default model: default-model.md
  - Weights and licences: weights.md
  - Command line: cli.md
  - Python API: python-api.md
  - Outputs: outputs.md
  - Video: video.md
  - ROS bags: ros-bags.md
  - Live camera: live-camera.md
  - Adapting to your cameras: adapting.md
  - ROS 2 node: ros2.md
  - Many machines: many-machines.md
  - Browser app: app.md
  - Multi-view stereo: mvs.md
  - Monocular priors and ablation: priors.md
  - Training: training.md
  - Datasets and evaluation: evaluation.md
  - Performance: performance.md
  - Deployment: deployment.md
  - Fidelity to the official code: fidelity.md
  - Development: development.md
  - Reference:
      - Command-line reference: reference/cli.md
      - Benchmarks, formats and metrics: reference/benchmarks.md
      - API:
          - monsterpp.core: reference/api/core.md
          - monsterpp.io: reference/api/io.md
          - monsterpp.mono: reference/api/mono.md
          - monsterpp.weights: reference/api/weights.md
          - monsterpp.models: reference/api/models.md
          - monsterpp.runtimes, export: reference/api/runtimes.md
          - monsterpp.inference: reference/api/inference.md
          - monsterpp.stream: reference/api/stream.md
          - monsterpp.eval: reference/api/eval.md
          - monsterpp.methods: reference/api/methods.md
          - monsterpp.train: reference/api/train.md
          - monsterpp.jobs: reference/api/jobs.md
          - monsterpp.ros2: reference/api/ros2.md
