site_name: piezohyd-gym
site_description: >-
  A simulator of a piezohydraulic microjet actuator, the Gymnasium environment
  PiezoHydraulic-v0 and a control benchmark with classical and Stable-Baselines3 agents.
repo_name: piezohyd-gym
docs_dir: docs
strict: true

# the figure script and the Griffe extension live in docs/ but are not pages
exclude_docs: |
  *.py

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - toc.follow
  palette:
    - scheme: default
      primary: blue grey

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
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            # the docstrings are plain reStructuredText-flavoured prose, not one style;
            # no docstring style keeps mkdocstrings from parsing (and warning on) them
            docstring_style: null
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_if_no_docstring: false
            members_order: source
            filters: ["!^_"]
            heading_level: 2
            show_signature_annotations: false
            separate_signature: true
            extensions:
              - docs/griffe_package_dir.py:PackageDirMapping

validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn

nav:
  - Home: index.md
  - The model: model.md
  - The environment: environment.md
  - Controllers and the benchmark: controllers.md
  - Training and HPO: training-and-hpo.md
  - Loading models safely: safety.md
  - Results: results.md
  - Speed: speed.md
  - API reference:
      - Overview: api/index.md
      - Simulator: api/simulator.md
      - Environments and wrappers: api/envs.md
      - Agents: api/agents.md
  - Design notes:
      - design/index.md
      - "Two tracks: ideal and deploy": design/tracks.md
      - Learned controllers on the tracks: design/learned-controllers.md
      - The valve seat: design/seat.md
      - The jet's flow: design/jet-flow.md
      - Calibration check: design/calibration-check.md
      - A membrane law that conserves energy: design/membrane-law.md
      - Ambient pressure and free air: design/ambient.md
      - Bandwidth and nozzle inertance: design/bandwidth.md
      - "Damping: rubber, added mass, nozzle loss": design/damping.md
      - Integrator accuracy: design/accuracy.md
      - Temperature: design/temperature.md
      - The batch kernel: design/batch-kernel.md
