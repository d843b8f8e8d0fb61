"""Stateless refinement workers: PyBullet worlds, OMPL motion planning, domain refiners."""
