"""Simulation: the PSM executing a stitch with CLIK and joint saturation, the paper's experiments,
the MTM plant and the simulated operator.

Owns: time-stepped simulations (pure functions of their inputs). Imports models, kinematics, grasp,
optimiser and control; must not import zenoh, viser or FastAPI.
"""
