# The curious robot at play (paper §IV-B): the 12-step loop of §III-B on a robot.
# robot=sim (default: the MuJoCo stand-in) or robot=katana (a real Katana + camera).
# Every key and its default is in the schema, jaxcur.apps.play.PlayJob (a
# jaxcur.robot.play.PlayConfig: interactions, seed, method, plugins, retries, agent, motor,
# safety, perception, faults; and resume, video, frames, progress): Hydra checks keys and
# types when it composes, PlayJob the values before any work starts.
defaults:
  - play_schema
  - robot: sim
  - override hydra/callbacks: failed_jobs
  - override hydra/job_logging: console
  - _self_

hydra:
  output_subdir: null  # Hydra's records stay out of the run directory (docs/usage.md: The results store)
  run:
    dir: results/play/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
