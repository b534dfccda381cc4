# A vectorized sweep (jaxcur-sweep): every grid point x seeds in one jitted call per method.
# Every key, its type and its default is jaxcur.config.SweepConfig (documented there): the
# grid (GridConfig) spans the numeric agent hyperparameters, `agent` holds the rest. Print
# the whole config with: jaxcur-sweep --cfg job
defaults:
  - sweep_schema
  - override hydra/callbacks: study
  - override hydra/job_logging: console
  - override hydra/help: engine
  - _self_

methods: [optimistic, curiosity]
seeds: 32
steps: 1000

hydra:
  output_subdir: null  # Hydra's records stay out of the run directory (docs/usage.md: The results store)
  run:
    dir: results/sweep/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
