# Paper Fig. 5: distance of the predictors to the true model, for three methods (jaxcur-fig5).
# Every key, its type and its default is jaxcur.config.Fig5Config (documented there): Hydra
# checks keys and types against it when it composes, Fig5Config the value ranges before any
# work starts. Print the whole config with: jaxcur-fig5 --cfg job
defaults:
  - fig5_schema
  - override hydra/callbacks: study
  - override hydra/job_logging: console
  - override hydra/help: engine
  - _self_

hydra:
  output_subdir: null  # Hydra's records stay out of the run directory (docs/usage.md: The results store)
  run:
    dir: results/fig5/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: results/fig5-multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
