"""The pure core (JAX and NumPy only): the block-world, the RLS predictors, the transition
model, learning progress, LSPI, the agent and its intrinsic-reward signals (paper §III).

Every function is written for one seed and `vmap`ped by the engine (`jaxcur.engine`); no
config library, table or plot is imported here.
"""
