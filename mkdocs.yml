# The documentation site: `mkdocs serve` to browse it, `mkdocs build --strict` in CI (.ci/run).
# Needs the `docs` extra (in `dev`). The pages are docs/*.md; README.md links into them.
site_name: wipcart
site_description: >-
  Gymnasium/MuJoCo benchmark: a wheeled inverted pendulum pushing and pulling a cart, the
  paper's observer-based controller and learned residual policies
docs_dir: docs
theme:
  name: material
  font: false # offline: no Google fonts
  palette:
    - scheme: default
      primary: indigo
      accent: teal
      toggle:
        icon: material/brightness-4
        name: Dark mode
    - scheme: slate
      primary: indigo
      accent: teal
      toggle:
        icon: material/brightness-7
        name: Light mode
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
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            members_order: source

markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
      # GitHub's anchors (one hyphen per space, kept doubled), so that a link works on
      # GitHub and on the site alike
      slugify: !!python/object/apply:pymdownx.slugs.slugify
        kwds:
          case: lower
  - pymdownx.superfences
  - pymdownx.highlight

# docs/results holds the published results, docs/experiments the probes and earlier runs
# (13 MB in all): the site copies the pages, the figures and the files a page links to, not
# the raw episodes and traces.
exclude_docs: |
  *.csv
  *.csv.gz
  *.json.gz
  *.npz
  traces/
  *.json
  !results/throughput/*.json
  !experiments/throughput/*.json
  !experiments/throughput/bench_noslip_probe_20261221/*.json

# Result pages are written by the commands (`wipcart benchmark`, `wipcart leaderboard`, ...);
# the two index pages list them, and a new one need not be added to the nav to build.
not_in_nav: |
  results/**/summary.md
  results/**/leaderboard.md
  results/**/convergence.md
  results/robustness/robustness.md
  results/reproduction/reproduction.md
  experiments/**/summary.md
  experiments/**/leaderboard.md

validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: info
    unrecognized_links: info

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Environments:
      - Using the environments: environments.md
      - ObserverTest: environments/ObserverTest.md
      - RampTraverse: environments/RampTraverse.md
      - PushCartRamp: environments/PushCartRamp.md
      - PullCart: environments/PullCart.md
      - PushCartBump: environments/PushCartBump.md
  - The paper's controller: paper.md
  - Classical controllers: classical.md
  - Benchmarking and scoring: benchmarking.md
  - Your own controller: controllers.md
  - Learned controllers: learned.md
  - Sweeps and the leaderboard: sweeps.md
  - Tutorials:
      - tutorials/index.md
      - tutorials/residual_on_your_base.md
      - tutorials/add_a_scenario.md
      - tutorials/leaderboard_row.md
  - Sensing: sensing.md
  - Other RL libraries: interop.md
  - Throughput: throughput.md
  - Batched worlds: vector.md
  - Physics and validation: physics.md
  - Design: design.md
  - Contributing: contributing.md
  - API reference:
      - api/index.md
      - Environments: api/envs.md
      - Baselines: api/baselines.md
      - Evaluation: api/evaluation.md
      - Agents: api/agents.md
      - Your own controllers: api/external.md
      - Paired statistics: api/paired.md
  - Results:
      - results/index.md
      - Reproduction of the paper: results/reproduction/reproduction.md
      - Robustness grid: results/robustness/robustness.md
      - Main job: results/main_test/summary.md
      - Leaderboard residuals_v2: results/sweeps/residuals_v2/leaderboard.md
      - Leaderboard pure_rl_v2: results/sweeps/pure_rl_v2/leaderboard.md
      - Physics convergence: results/physics/convergence.md
      - Physics convergence, 1000 PushCartBump episodes: results/physics/bump1000/convergence.md
  - Experiments:
      - experiments/index.md
      - Experiments log: experiments/log.md
