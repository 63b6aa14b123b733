"""Control: the cascaded flight controllers and the potential fields that steer heuristics.

Foundation layer: nothing here imports tasks, policies, training or evaluation.
"""
