"""Training: configuration, rsl-rl runner, checkpoints, curriculum, warm start, vectorised worlds.

The command line is ``python -m psto_mj.train`` (:mod:`psto_mj.train`).
"""
