# Every registered signal of SPEC §5 side by side: jaxcur-fig5 --config-name signals
# (make signals). The Fig. 5 job with all methods; any fig5 key can be overridden.
defaults:
  - fig5
  - _self_

methods: [random, optimistic, curiosity, info_gain, kl, error_reduction, count, true_progress]

hydra:
  run:
    dir: results/signals/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: results/signals-multirun/${now:%Y-%m-%d_%H-%M-%S}
