# Perception and calibration on random rendered scenes (paper §III-A).
# Types and keys are checked by the schema in experiments/perception_eval.py when Hydra
# composes; value ranges by EvalConfig / PerceptionConfig before any work starts.
defaults:
  - perception_eval_schema
  - override hydra/callbacks: failed_jobs
  - override hydra/job_logging: console
  - override hydra/help: engine
  - _self_

scenes: 50            # random arrangements rendered and scored
seed: 0               # seeds the scenes, the sim and the camera's noise
noise: false          # true: every snapshot gets image noise and a light change
image_noise: 8.0      # grey-level std of the pixel noise (with noise=true)
light_jitter: 0.3     # light intensity spread, ±30% (with noise=true)
visible_pixels: 200   # a top face showing this many pixels must be detected; one showing
                      # fewer than half of it must not be
perception:
  close_size: 3       # closing kernel side (odd; 1 = none)
  max_hole_area: 60   # enclosed holes up to this many pixels are filled
  min_area: 150       # smaller components are not blocks
  # rules: colour -> {L: [lo, hi], a: [lo, hi], b: [lo, hi]} in 8-bit L*a*b*; defaults from
  # jaxcur.robot.perception.DEFAULT_RULES (via the schema), e.g. perception.rules.red.L=[60,255]

hydra:
  output_subdir: null  # Hydra's records stay out of the run directory (README: Results store)
  run:
    dir: results/perception_eval/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
