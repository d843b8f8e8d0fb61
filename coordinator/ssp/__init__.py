"""The abstract-level solver: heuristic search for max-probability, then min-cost policies."""

from coordinator.ssp.lao import LAOStar, SolveResult, SolverTimeout, solve

__all__ = ["LAOStar", "SolveResult", "SolverTimeout", "solve"]
