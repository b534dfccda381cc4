# Throughput of the batch engine (python experiments/bench.py).
defaults:
  - bench_schema
  - override hydra/callbacks: failed_jobs
  - override hydra/job_logging: console
  - override hydra/help: engine
  - _self_

methods: [curiosity, optimistic, random]  # any registered signals
plugins: []         # modules to import first: signals of your own
seeds: [1, 64, 256, 1024, 4096]
steps: 1000
dtype: float32
repeats: 3          # timed runs per case; the median is reported
rounds: 1           # measure every case this often, the cases alternating; the median is reported
reference_steps: 1000  # steps of the NumPy reference, on one seed
devices: null       # CPU devices to spread the seeds over; null = one per core
quick: false        # true: a CI-sized run (curiosity, 64 seeds, 100 steps)

hydra:
  output_subdir: null  # Hydra's records stay out of the run directory (README: Results store)
  run:
    dir: results/bench/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
