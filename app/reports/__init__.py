"""Figures: PNG plots of experiments, optimisation runs and cost maps (matplotlib, Agg backend).

Owns: drawing and writing image files. Imports sim/optimiser results; nothing imports it but the
CLI and services.
"""
