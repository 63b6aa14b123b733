"""Perception: what a pursuer makes of its sensors and its teammates' messages.

- :mod:`~psto_mj.perception.psto`: the Predictive Spatio-Temporal Observation encoder;
- :mod:`~psto_mj.perception.boundary`: the arena wall as analytic LiDAR returns;
- :mod:`~psto_mj.perception.predictor`: evader motion predictors (LSTM, constant velocity);
- :mod:`~psto_mj.perception.pipeline`: the intent pipeline from estimated states to the PSTO.

Foundation layer: nothing here imports tasks, policies, training or evaluation.
"""
