site_name: robustik
site_description: Robust inverse kinematics for serial manipulators, weighted damped least squares with dynamic weighting
docs_dir: docs
site_dir: out/site
strict: true
repo_url: ""
edit_uri: ""

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - The method: method.md
  - The controller: controller.md
  - Position IK: ik.md
  - The server protocol: protocol.md
  - Robots and models: robots.md
  - Reliability: reliability.md
  - Examples: examples.md
  - The demo's report: demo.md
  - Benchmarks:
      - Overview: benchmarks/index.md
      - Start-up time: benchmarks/startup.md
      - Position IK against peers: benchmarks/ik.md
      - Tracking against pink and mink: tracking.md
      - Tracking, position and tool axis: tracking-axis.md
      - Tracking, position alone: tracking-position.md
      - Tracking with and without curvature: benchmarks/curvature.md
      - The server's soak: soak.md
      - The demo's figures: benchmarks/demo.md
      - Recorded figures: benchmarks/recorded.md
  - API reference:
      - robustik: reference/index.md
      - Models and robots: reference/model.md
      - Solver and schemes: reference/solver.md
      - Controller: reference/controller.md
      - Position IK: reference/ik.md
      - Server and client: reference/server.md
      - Simulation and report: reference/sim.md
      - Errors: reference/errors.md
  - Changelog: changelog.md

markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true

extra_javascript:
  - https://unpkg.com/mathjax@3/es5/tex-mml-chtml.js

hooks:
  - docs/hooks/roles.py

plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: google
            show_source: false
            show_root_heading: true
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            filters: ["!^_"]
            heading_level: 2
