site_name: teachbench
site_description: Teach SoftBank's Pepper to grasp by demonstration, and review what it learned.
repo_url: https://github.com/teachbench/teachbench
edit_uri: ""
strict: true
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            show_source: false
            show_root_heading: true
            members_order: source
            docstring_style: sphinx
hooks:
  - docs/hooks.py
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.details
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - User's guide:
      - The Robot page: guide/robot.md
      - Demos: guide/demos.md
      - Targets and calibration: guide/targets.md
      - Pipeline and jobs: guide/pipeline.md
      - Models and comparisons: guide/models.md
      - The 3D view: guide/view3d.md
      - Recording with the bridge: guide/bridge.md
      - Accounts, roles and snapshots: guide/accounts.md
  - How it works:
      - The robot and the simulation: robot-model.md
      - The method and the learning library: learning.md
      - Evaluation: evaluation.md
      - Data formats: formats.md
  - Running it for a lab: deployment.md
  - Reference:
      - Command line: reference/cli.md
      - HTTP API: reference/api.md
      - Job kinds: reference/job-kinds.md
      - Python modules: reference/python.md
  - Results: results.md
  - Development: development.md
