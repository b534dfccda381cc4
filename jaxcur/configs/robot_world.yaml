# The abstract world matched to the robot (paper §IV-B; jaxcur/robot): 4 blocks, towers of at
# most 3, so placements on heights 0..2 as on the arm, and the robot's floor: attention admits
# a floor placement as the one pair (0, 0) (a free floor point has no support edge, so no
# feature bit is on), so only action 0 is available on the floor (docs/results.md, "Does the
# robot play the engine's game?"). jaxcur-fig5 --config-name robot_world
defaults:
  - fig5
  - _self_

world:
  n_blocks: 4
  max_height: 3
  floor_actions: 1

hydra:
  run:
    dir: results/robot_world/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: results/robot_world-multirun/${now:%Y-%m-%d_%H-%M-%S}
