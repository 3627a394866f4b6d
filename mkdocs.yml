# The documentation site: `mkdocs build --strict` (part of the README's test command) builds it
# into site/, running every gallery script of examples/ on the way; `mkdocs serve` to read it.
site_name: swarm
site_description: Steer a simulated magnetic microswarm through a vascular network in real time.
repo_url: https://example.org/swarm
edit_uri: ""
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - navigation.footer
    - content.code.copy
    - search.suggest
  palette:
    - scheme: default
      primary: indigo

exclude_docs: |
  make_*.py
  hooks.py
  incoming/

validation:
  nav:
    omitted_files: info
    not_found: warn
    absolute_links: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn

hooks:
  - docs/hooks.py

plugins:
  - search
  - gallery:
      examples_dirs: examples
      gallery_dirs: docs/generated/gallery
      filename_pattern: /plot_
      download_all_examples: false
      abort_on_example_error: true
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            show_source: false
            show_root_heading: true
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            docstring_style: google
            merge_init_into_class: true

markdown_extensions:
  - admonition
  - attr_list
  - def_list
  - footnotes
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.superfences
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.snippets:
      base_path: [.]
      check_paths: true

extra_javascript:
  - javascripts/mathjax.js
  - https://cdn.jsdelivr.net/npm/mathjax@3/es5/tex-mml-chtml.js

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Tutorials:
      - Your own network: tutorials/own-network.md
      - A CFD export: tutorials/cfd-export.md
      - A parametric study on a cluster: tutorials/cluster-study.md
      - Python and notebooks: tutorials/notebook.md
      - A human study: tutorials/human-study.md
      - Experiments from video: tutorials/experiments.md
      - The rig: tutorials/rig.md
      - 3-D networks: tutorials/3d.md
  - How-to:
      - Steer live: howto/steer.md
      - The Novint Falcon: howto/falcon.md
      - Headless trials: howto/headless.md
      - Autopilots: howto/autopilots.md
      - Sweeps: howto/sweep.md
      - Which assumption matters: howto/sensitivity.md
      - Prepare a machine: howto/warmup.md
      - Run on a GPU: howto/gpu.md
      - Flow fields: howto/flow.md
      - Session logs: howto/logs.md
      - Large swarms: howto/large-swarms.md
      - Replay: howto/replay.md
      - Reports: howto/report.md
      - The Figure 6 check: howto/validate.md
      - Export a video: howto/video.md
      - The camera beside the simulation: howto/camera.md
      - Power before people: howto/study-power.md
      - Steer in 3-D: howto/steer-3d.md
      - A 3-D CFD table as the flow: howto/cfd-3d.md
  - Gallery: generated/gallery
  - Reference:
      - Commands: reference/commands.md
      - Python API: reference/api.md
      - The model: reference/model.md
      - The model in 3-D: reference/model-3d.md
      - Physics options: reference/physics.md
      - Networks: reference/networks.md
      - File formats:
          - Overview: reference/schemas.md
          - Session log v1: reference/schemas/log-v1.md
          - Experiment log v2: reference/schemas/log-v2.md
          - Session log v3 (rig): reference/schemas/log-v3.md
          - Session log with a camera: reference/schemas/log-camera.md
          - Session log v4 (3-D): reference/schemas/log-v4.md
          - Network file v1: reference/schemas/network-v1.md
          - Network file v2 (3-D): reference/schemas/network-v2.md
          - Flow field v1: reference/schemas/flow-field-v1.md
          - Config file v1: reference/schemas/config-v1.md
          - Gradient script v1: reference/schemas/script-v1.md
          - Sweep folder v1: reference/schemas/sweep-v1.md
          - Rig calibration v1: reference/schemas/rig-v1.md
          - Actuator over TCP v1: reference/schemas/actuator-tcp-v1.md
      - Performance: reference/performance.md
      - Layout: reference/layout.md
  - Changelog: changelog.md
