# The documentation site: `mkdocs serve` (live preview) or `mkdocs build --strict` (what CI runs, through
# tests/test_docs.py). Needs the docs extra: pip install -e '.[docs]' (pinned in requirements.lock).
site_name: compasscal
site_description: Magnetometer calibration, tilt-compensated true heading and autopilot export
docs_dir: docs
strict: true
theme:
  name: material
  features:
    - content.code.copy
    - navigation.sections
nav:
  - Home: index.md
  - How to record, and what the numbers mean: recording.md
  - Tutorials:
      - Arduino / ESP32 serial CSV: tutorials/serial-csv.md
      - ArduPilot log: tutorials/ardupilot.md
      - PX4 log: tutorials/px4.md
      - ROS 2 bag: tutorials/ros2.md
      - Large vehicle (the paper's procedure): tutorials/vehicle.md
      - Flight log with motor current: tutorials/flight.md
      - Live: tutorials/live.md
      - A fleet's logs on Dask: tutorials/fleet.md
  - Command-line reference: reference/cli.md
  # one section per layer, as the package's folders are (tests/test_layers.py); each page named by its module
  - API reference:
      - compasscal (the package front): reference/compasscal.md
      - "Layer 0: geometry":
          - compasscal.geometry.heading: reference/geometry/heading.md
      - "Layer 1: data, geomag":
          - compasscal.data.calibration: reference/data/calibration.md
          - compasscal.data.quality_record: reference/data/quality_record.md
          - compasscal.geomag: reference/geomag.md
      - "Layer 2: quality":
          - compasscal.quality.verdict: reference/quality/verdict.md
      - "Layer 3: pipeline, heading, vehicle, flight, live, fleet":
          - compasscal.pipeline: reference/pipeline.md
          - compasscal.heading.table: reference/heading/table.md
          - compasscal.vehicle: reference/vehicle.md
          - compasscal.flight: reference/flight.md
          - compasscal.live: reference/live.md
          - compasscal.fleet: reference/fleet.md
      - "Layer 4: export":
          - compasscal.export: reference/export.md
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: sphinx
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            filters: ["!^_"]
            show_signature_annotations: true
            separate_signature: true
validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    unrecognized_links: warn
