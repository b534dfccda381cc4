# Perception and calibration on random rendered scenes (paper §III-A).
# Every key and its default is in the schema, jaxcur.apps.perception_eval.EvalConfig
# (scenes, seed, noise, image_noise, light_jitter, visible_pixels, perception): Hydra checks
# keys and types when it composes, EvalConfig / PerceptionConfig the values before any work.
# perception.rules: colour -> {L, a, b} ranges in 8-bit L*a*b*, defaults from
# jaxcur.robot.pipeline.perception.DEFAULT_RULES, e.g. perception.rules.red.L=[60,255]
defaults:
  - perception_eval_schema
  - override hydra/callbacks: failed_jobs
  - override hydra/job_logging: console
  - override hydra/help: engine
  - _self_

hydra:
  output_subdir: null  # Hydra's records stay out of the run directory (docs/usage.md: The results store)
  run:
    dir: results/perception_eval/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
