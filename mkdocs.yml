site_name: vsasfm
site_description: >-
  Image-based visual servoing coupled with active structure from motion (Spica, Robuffo
  Giordano, Chaumette, ICRA 2014): library and simulator
repo_name: vsasfm
docs_dir: docs
site_dir: site
strict: true

theme:
  name: material
  font: false  # no Google Fonts request from the built pages
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight

hooks:
  - docs/hooks/reference.py

exclude_docs: |
  hooks/

plugins:
  - search
  - autorefs
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: numpy
            show_source: true
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            heading_level: 2
            merge_init_into_class: true
            show_signature_annotations: true
            separate_signature: true

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.details


nav:
  - Home: index.md
  - Quick start: quickstart.md
  - Guide: guide.md
  - Concepts: concepts.md
  - Spheres, cylinders, spherical points: features.md
  - How-to:
      - Your own loop on a real robot: howto/own-loop.md
      - Your own target: howto/own-target.md
      - Your own robot (URDF): howto/own-robot.md
      - The estimator alone: howto/estimator.md
      - On a ROS 2 robot (node, sim-node, track): howto/ros2.md
      - Lens distortion and calibration files: lens.md
      - Recorded sequences: sequences.md
      - ROS bags: bags.md
      - Viewing a run (Foxglove): viewing.md
      - Sweeps on a Dask cluster: howto/dask.md
  - Reference:
      - Configuration: reference/configuration.md
      - File formats: formats.md
      - Command line: cli.md
      - Output folders: output_folders.md
  - API:
      - ServoLoop: api/loop.md
      - RunLogger: api/logger.md
      - Control laws: api/control.md
      - Estimation: api/estimation.md
      - Features: api/features.md
      - Robots: api/robots.md
      - Compiled core: api/core.md
      - Simulator: api/sim.md
      - Experiments: api/experiments.md
      - Campaigns: api/campaign.md
  - Findings (where it departs from the paper): findings.md
  - Joint limits: joint_limits.md
  - Robust by default: robust.md
  - Reports:
      - Overview: reports.md
      - Default scenario (AprilTag): report_default_apriltag.md
      - Default scenario (camera): report_default_camera.md
      - Default scenario (image): report_default_image.md
      - Default scenario (MuJoCo): report_default_mujoco.md
      - Panda: report_panda.md
      - UR5e: report_ur5e.md
      - Near the goal: near_goal.md
      - Robustness sweep: robustness/report.md
