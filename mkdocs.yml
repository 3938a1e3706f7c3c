# The docs site: `make docs` builds it into site/ (strict: a warning, a broken link or a page
# left out of the nav fails the build). The pages are docs/; the Python API is read from the
# docstrings by mkdocstrings; docs/reference/ is generated (make reference).
site_name: drake-imp
site_description: Robust task-space impedance control (ISMC + DOB) for high-DOF arms on Drake
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features: [navigation.sections, navigation.top, search.highlight, content.code.copy]
  palette: {primary: indigo}
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            show_source: false
            show_root_heading: true
            show_root_full_path: false
            members_order: source
            merge_init_into_class: true
            show_if_no_docstring: false
            filters: ["!^_"]
markdown_extensions:
  - admonition
  - tables
  - toc: {permalink: true}
  - pymdownx.superfences
  - pymdownx.highlight
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
nav:
  - Home: index.md
  - Tutorial: tutorial.md
  - How-to:
      - The paper's experiment: results.md
      - Scenario files: scenarios.md
      - Your own arm: own_arm.md
      - Behind a driver: driver.md
      - The robot's reflexes: reflexes.md
      - Joint limits: limits.md
      - Tuning for the robot: tune.md
      - A Franka: franka.md
      - Torque limits and friction: actuators.md
      - Contact: contact.md
      - Collision: collision.md
      - Collision scenarios: collision_runs.md
      - Variable impedance: variable_impedance.md
      - Studies: studies.md
      - Live session: live.md
      - A robot over LCM: robot.md
      - Real time and bad packets: realtime.md
      - The controller in Python: api.md
  - Reference:
      - Scenario keys: reference/scenario.md
      - Study keys: reference/study.md
      - Command line: reference/cli.md
      - Python API: reference/python.md
  - Explanations:
      - The method: paper.md
      - Architecture: architecture.md
      - Performance: performance.md
      - Tests: tests.md
      - Measurements: measurements.md
