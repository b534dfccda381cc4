# The curious robot at play (paper §IV-B): the 12-step loop of §III-B on a robot.
# robot=sim (default: the MuJoCo stand-in) or robot=katana (a real Katana + camera).
defaults:
  - robot: sim
  - override hydra/callbacks: failed_jobs
  - override hydra/job_logging: console
  - _self_

interactions: 150   # block placements to play
seed: 0             # every random draw of interaction k comes from (seed, k)
method: curiosity   # any registered signal but the oracle true_progress (README: Methods)
plugins: []         # modules to import first: signals of your own
resume: false       # true: continue the run in hydra.run.dir where it stopped
retries: 3          # re-perceive / re-grasp attempts before a clean stop (state saved)
video: true         # write play.mp4 (camera frames with overlays)
frames: [0, 1, 2, 50, 100, 149]  # interactions whose overlay frames go to frames/*.png
progress: true      # print one line per interaction
agent:
  alpha: 1.0        # RLS regularizer (paper: 1)
  gamma: 0.9        # LSPI discount (paper: 0.9)
  transition_lr: null  # Eq. (1) mu: null = 1/n, or a constant in (0, 1]
  reward: observed  # observed (LP realised at the last try; SPEC §2) | expected (recomputed)
  lspi_max_iter: 50
motor:
  travel_height: 0.12  # m, gripper height between pick and place
  release_gap: 0.001   # m, the block's bottom above the surface when released
  place_yaw: 0.0       # rad, the fixed orientation blocks are placed with
safety:
  margin: 0.002     # m, extra clearance around each finger
  nudge: 0.003      # m, how far a pick may be moved off a block's centre
faults:
  rate: 0.0         # probability per interaction of injecting one fault (sim only)
  kinds: [grasp_slip, block_knocked, perception_miss, camera_fail]

hydra:
  output_subdir: null  # Hydra's records stay out of the run directory (README: Results store)
  run:
    dir: results/play/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
