# Paper Fig. 5: distance of the predictors to the true model, for three methods.
# Types and keys are checked by the schema in experiments/fig5.py when Hydra composes;
# value ranges by jaxcur.config before any work starts.
defaults:
  - fig5_schema
  - override hydra/callbacks: failed_jobs
  - override hydra/job_logging: console
  - override hydra/help: engine
  - _self_

seeds: 500          # seeds per method; seed i uses fold_in(key(seed), i)
steps: 2000         # agent steps per seed
methods: [random, optimistic, curiosity]  # any registered signals (README: Methods)
seed: 0             # base seed
dtype: float32      # float32 | float64
chunk: 250          # steps per jitted scan call (the progress bar ticks once a chunk)
trace_seeds: [0]    # seeds whose per-step LP and P(stable) tables go to trace.parquet (Fig. 7)
plugins: []         # modules to import first: signals of your own (README: Add your own signal)
world:
  n_blocks: 8       # N blocks; with max_height null, placement heights 0..N-1, states 0..N
  max_height: null  # towers stop at this height (null = n_blocks); placement heights 0..max_height-1
agent:
  alpha: 1.0        # RLS regularizer (paper: 1)
  gamma: 0.9        # LSPI discount (paper: 0.9)
  transition_lr: null  # Eq. (1) mu: null = 1/n (count-based), or a constant in (0, 1]
  reward: observed  # observed (LP realised at the last try; SPEC §2) | expected (recomputed)
  lspi_max_iter: 50 # cap on policy-iteration sweeps per step
progress: true      # show a progress bar
cores: null         # CPU devices/threads this job may use; null = all cores. Set it when
                    # jobs share a machine (hydra/launcher=joblib): n_jobs x cores <= cores

hydra:
  output_subdir: null  # Hydra's records stay out of the run directory (README: Results store)
  run:
    dir: results/fig5/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: results/fig5-multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
