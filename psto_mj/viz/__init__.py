"""Visualisation: rerun recordings of episodes and replays, and the shared colour palette.

Video (MP4) rendering is ``python -m psto_mj.render`` (:mod:`psto_mj.render`).
"""
