# Hyperparameter search with Optuna (hydra-optuna-sweeper): minimises the objective that
# jaxcur-fig5 returns, the mean over seeds of one method's final distance (or its
# area under the curve), over agent.alpha, agent.gamma and agent.transition_lr.
#
#   jaxcur-fig5 --config-name search -m          # 20 trials (docs/usage.md: A hyperparameter search with Optuna)
#   jaxcur-fig5 --config-name search -m objective.metric=distance_auc \
#       hydra.sweeper.n_trials=40 methods=[optimistic]
#
# Each trial is a fig5 run in <sweep dir>/<trial>; the study is stored in
# <sweep dir>/study.db (rerun the same command with the same hydra.sweep.dir to resume it and
# add trials) and the best parameters in <sweep dir>/optimization_results.yaml. A trial that
# fails (a bad value, a numerics stop) is recorded as failed in the study, which goes on.
# At the end: the study's summary (jaxcur-aggregate over the sweep dir), then the winner's
# curse measured: the top reeval.top_k trials and the defaults rerun on fresh seeds
# (<sweep dir>/reeval/summary.csv).
defaults:
  - fig5
  - override hydra/sweeper: optuna
  - override hydra/sweeper/sampler: tpe
  - _self_

methods: [curiosity]
seeds: 100
steps: 500
trace_seeds: []
progress: false
# objective.metric (final_distance | distance_auc) and objective.method (null: the only
# method): jaxcur.config.ObjectiveConfig

hydra:
  hydra_logging:
    loggers:
      alembic:  # Optuna's storage layer lists its plugins at INFO
        level: WARNING
  sweep:
    dir: results/search/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  sweeper:
    direction: minimize
    study_name: search
    storage: sqlite:///${hydra.sweep.dir}/study.db
    n_trials: 20
    n_jobs: 1
    max_failure_rate: 1.0  # a failed trial is recorded as failed; the study goes on
    sampler:
      seed: 0
    params:
      agent.alpha: tag(log, interval(0.01, 100))
      agent.gamma: interval(0.0, 0.99)
      agent.transition_lr: choice('null', 0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0)  # 'null': 1/n
