# A vectorized sweep (python experiments/sweep.py): every grid point x seeds in one jitted
# call per method. The grid spans the numeric agent hyperparameters; `agent` holds the rest.
defaults:
  - override hydra/callbacks: failed_jobs
  - override hydra/job_logging: console
  - override hydra/help: engine
  - _self_

grid:
  alpha: [0.3, 1.0, 3.0]
  gamma: [0.5, 0.9]
  transition_lr: [null, 0.1]   # null = 1/n
methods: [optimistic, curiosity]  # any registered signals
plugins: []         # modules to import first: signals of your own
seeds: 32
steps: 1000
seed: 0
dtype: float32
chunk: 250
world:
  n_blocks: 8
  max_height: null  # towers stop at this height (null = n_blocks); placement heights 0..max_height-1
agent:
  reward: observed  # observed (LP realised at the last try; SPEC §2) | expected (recomputed)
  lspi_max_iter: 50
progress: true

hydra:
  output_subdir: null  # Hydra's records stay out of the run directory (README: Results store)
  run:
    dir: results/sweep/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
