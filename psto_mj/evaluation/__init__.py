"""Evaluation: episode rollouts, the condition grid, success and capture-time statistics, the
paper's reference numbers and the report. The command line is ``python -m psto_mj.evaluate``.
"""
