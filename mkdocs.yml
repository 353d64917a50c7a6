# The documentation site: `make docs` builds it into site/ (strict: a broken link, a page
# missing from nav or a docstring reference that does not resolve fails the build, and
# `make test` runs the same check). The API pages are generated from the docstrings.
site_name: avid_rl
site_description: AVID (Smith et al., RSS 2020) as modular TorchRL components with Hydra configs
docs_dir: docs
site_dir: site
strict: true
theme:
  name: mkdocs
nav:
  - Home: index.md
  - The lab: sim.md
  - Collecting data: collecting.md
  - Translation: translation.md
  - World model, classifiers, planners: world_model.md
  - The main job: main_job.md
  - Diagnostic ladder: diagnose.md
  - Sweeps and launchers: sweeps.md
  - Loggers: loggers.md
  - Adding a method: adding_a_method.md
  - TensorDict keys: keys.md
  - Architecture: architecture.md
  - API reference:
      - Simulator and envs: api/sim.md
      - Data: api/data.md
      - Translation: api/translation.md
      - World model: api/world_model.md
      - Planners: api/planners.md
      - Learning (Algorithm 1, evaluation): api/learning.md
      - Methods: api/methods.md
      - Runs, jobs, diagnostics: api/runs.md
      - Utilities: api/utilities.md
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          options:
            show_source: false
            docstring_style: sphinx
            members_order: source
            show_signature_annotations: true
            separate_signature: true
            filters: ["!^_"]
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
