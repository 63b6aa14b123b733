"""Training: the policy with MAPPO on rsl-rl, and the evader predictor.

Policy: :mod:`~psto_mj.training.config` (``TrainConfig`` and presets),
:mod:`~psto_mj.training.runner` (the run on rsl-rl), :mod:`~psto_mj.training.algorithms` (its PPO,
SAC and distillation), :mod:`~psto_mj.training.checkpoints`,
:mod:`~psto_mj.training.progress` (progress.csv and its plot), :mod:`~psto_mj.training.curriculum`,
:mod:`~psto_mj.training.warm_start` (behaviour cloning), :mod:`~psto_mj.training.vecenv`
(the vectorised worlds). Command line: ``python -m psto_mj.train`` (:mod:`psto_mj.train`).

Evader predictor: :mod:`~psto_mj.training.predictor_data` (simulated tracks),
:mod:`~psto_mj.training.predictor_fit` (the network and its fitting),
:mod:`~psto_mj.training.predictor_report` (accuracy and report). Command line:
``python -m psto_mj.predictor_train``.
"""
