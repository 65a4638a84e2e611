# The documentation site: `mkdocs build --strict` (CI runs it) writes site/; `mkdocs serve`
# previews it. mkdocs-material for the pages, mkdocstrings for the API reference from the
# docstrings, mkdocs-jupyter for the notebooks with their stored outputs (never executed here).
site_name: lrxr
site_description: Vision-and-Language Navigation with fine-grained landmark supervision, in JAX/Flax
repo_name: lrxr
docs_dir: docs
site_dir: site
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - navigation.indexes
    - content.code.copy
    - search.suggest
  palette:
    - scheme: default
      toggle: {icon: material/brightness-7, name: dark mode}
    - scheme: slate
      toggle: {icon: material/brightness-4, name: light mode}

extra_css:
  - stylesheets/extra.css

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.details

plugins:
  - search
  - autorefs
  - mkdocs-jupyter:
      execute: false
      include_source: true
      include: ["notebooks/*.ipynb"]
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            docstring_options:
              # Shapes and dtypes live in the prose (`[B, T] int32`), not in annotations.
              warn_missing_types: false
              # Parameters that share a description are documented together (`a, b: ...`).
              warn_unknown_params: false
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            show_signature_annotations: true
            separate_signature: true
            merge_init_into_class: true
            filters: ["!^_"]
            heading_level: 2

nav:
  - Home: index.md
  - User guide:
      - Install and test: guide/install.md
      - The quickstart: guide/quickstart.md
      - Concepts:
          - concepts/index.md
          - Graphs: concepts/graphs.md
          - Data: concepts/data.md
          - Features: concepts/features.md
          - Environment: concepts/env.md
          - Rollout: concepts/rollout.md
          - Metrics and rewards: concepts/metrics.md
          - Policy: concepts/policy.md
          - Training: concepts/training.md
          - Evaluation: concepts/evaluation.md
          - Re-initialization: concepts/reinit.md
      - The synthetic world: guide/synthetic.md
      - Notebooks:
          - notebooks/README.md
          - Graphs and data: notebooks/01_graphs_and_data.ipynb
          - Environment and re-initialization: notebooks/02_environment_and_reinit.ipynb
          - Rewards and metrics: notebooks/03_rewards_and_metrics.ipynb
          - Train and inspect: notebooks/04_train_and_inspect.ipynb
      - Architecture and contracts: architecture.md
  - The paper:
      - Tables 2-5: paper/tables.md
      - Claims: paper/claims.md
      - Tables on real data: paper/real-data.md
      - Tables 3 and 4 on real R2R: paper/real-r2r.md
      - Archive: paper/archive.md
  - Real data:
      - The data: real/data.md
      - R2R without images: real/r2r.md
      - Speaker and augmentation: real/speaker.md
      - Landmark alignment: alignment.md
  - Scoring predictions: guide/scoring.md
  - Several devices and hosts: guide/devices.md
  - Faults and preemption: guide/faults.md
  - Benchmarks: benchmarks.md
  - Building these docs: guide/docs.md
  - API reference:
      - api/index.md
      - Graphs: api/graphs.md
      - Data: api/data.md
      - Features: api/features.md
      - Environment: api/env.md
      - Rollout: api/rollout.md
      - Metrics: api/metrics.md
      - Rewards: api/rewards.md
      - Policy: api/policy.md
      - Training: api/training.md
      - Evaluation and re-initialization: api/evaluation.md
      - Scoring predictions: api/evaluate.md
      - Speaker: api/speaker.md
      - Alignment: api/alignment.md
      - Synthetic world: api/synthetic.md
      - Experiment data: api/experiment_data.md
      - The paper: api/paper.md
      - Infrastructure: api/infrastructure.md
