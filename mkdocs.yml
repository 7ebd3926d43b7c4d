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

# docs/ holds the results behind the tables (59 MB): the site copies the pages, the figures
# and the files a page links to, not the raw episodes and traces.
exclude_docs: |
  *.csv
  !benchmark/bump1000_test_20261218/episodes.csv
  *.csv.gz
  *.json.gz
  *.npz
  traces/
  *.json
  !benchmark/bench.json
  !benchmark/bench_*.json
  !benchmark/bench_noslip_probe_20261221/*.json

# Result pages are written by the commands (`wipcart benchmark`, `wipcart leaderboard`, ...);
# the nav lists them under Results, and a new one need not be added to build.
not_in_nav: |
  benchmark/*/summary.md
  sweeps/*/leaderboard.md
  physics/**/convergence.md
  robustness/robustness.md
  reproduction/reproduction.md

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
  - Experiments log: experiments.md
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
      - Reproduction of the paper: reproduction/reproduction.md
      - Robustness grid: robustness/robustness.md
      - Physics convergence: physics/convergence.md
      - Physics convergence, 1000 PushCartBump episodes: physics/bump1000/convergence.md
      - Benchmarks:
          - main_test: benchmark/main_test/summary.md
          - classical_test: benchmark/classical_test/summary.md
          - classical_ood: benchmark/classical_ood/summary.md
          - robustness_test: benchmark/robustness_test/summary.md
          - bump1000_test: benchmark/bump1000_test/summary.md
          - bump1000_test_20261218: benchmark/bump1000_test_20261218/summary.md
          - bump1000_feedforward_test: benchmark/bump1000_feedforward_test/summary.md
          - bump500_hold: benchmark/bump500_hold/summary.md
          - bump_grip_validation_paper: benchmark/bump_grip_validation_paper/summary.md
          - bump_grip_validation_tuned: benchmark/bump_grip_validation_tuned/summary.md
      - Sweeps:
          - residuals_v2: sweeps/residuals_v2/leaderboard.md
          - pure_rl_v2: sweeps/pure_rl_v2/leaderboard.md
          - residuals: sweeps/residuals/leaderboard.md
          - residuals_nofade: sweeps/residuals_nofade/leaderboard.md
          - pure_rl: sweeps/pure_rl/leaderboard.md
          - bump_crn: sweeps/bump_crn/leaderboard.md
          - bump_detector: sweeps/bump_detector/leaderboard.md
          - bump_feedforward: sweeps/bump_feedforward/leaderboard.md
          - bump_grip: sweeps/bump_grip/leaderboard.md
          - bump_hold: sweeps/bump_hold/leaderboard.md
          - pullcart_crn: sweeps/pullcart_crn/leaderboard.md
          - pullcart_feedforward: sweeps/pullcart_feedforward/leaderboard.md
          - pullcart_feedforward_fade: sweeps/pullcart_feedforward_fade/leaderboard.md
          - pullcart_long: sweeps/pullcart_long/leaderboard.md
          - pullcart_preview: sweeps/pullcart_preview/leaderboard.md
