site_name: crjax
site_description: "Collision Replay in JAX: learning scene geometry from bumping into things"
docs_dir: docs
site_dir: site
strict: true
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Scenes: scenes.md
  - The simulator: simulator.md
  - Training: training.md
  - Evaluation and the reproduction: evaluation.md
  - More than one machine: cluster.md
  - Echoes: echo.md
  - Speed: speed.md
  - The dataset format: dataset-format.md
  - Architecture: architecture.md
  - API reference:
      - Overview: api/index.md
      - crjax.config: api/config.md
      - crjax.scene: api/scene.md
      - crjax.sim: api/sim.md
      - crjax.render: api/render.md
      - crjax.echo: api/echo.md
      - crjax.datasets: api/datasets.md
      - crjax.models: api/models.md
      - crjax.train: api/train.md
      - crjax.evaluate: api/evaluate.md
      - crjax.report: api/report.md
      - crjax.bench: api/bench.md
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: null
            show_submodules: true
            show_source: false
            members_order: source
            show_root_heading: true
            heading_level: 2
            filters: ["!^_"]
