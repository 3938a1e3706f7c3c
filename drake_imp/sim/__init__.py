"""Simulation: the scenario schema and loading, robots (URDF -> plant + model) and the
environment, plant-side systems, reference sources, diagram assembly and simulate."""
