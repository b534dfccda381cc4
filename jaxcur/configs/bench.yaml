# Throughput of the batch engine (jaxcur-bench). Every key, its type and its default is
# jaxcur.config.BenchConfig (documented there). Print the whole config: jaxcur-bench --cfg job
defaults:
  - bench_schema
  - override hydra/callbacks: failed_jobs
  - override hydra/job_logging: console
  - override hydra/help: engine
  - _self_

hydra:
  output_subdir: null  # Hydra's records stay out of the run directory (docs/usage.md: The results store)
  run:
    dir: results/bench/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
