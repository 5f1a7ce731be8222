"""eelenv: posture selection of garden eels as solvers, a Gymnasium env and a benchmark.

The public API is re-exported here. Importing eelenv is light: it pulls in NumPy
and the posture core only (no casadi, torch, stable_baselines3 or matplotlib).
"""

from .posture import (
    Branch,
    Load,
    Posture,
    SolverError,
    Spectrum,
    continuation,
    passive,
    proprioceptive,
    stability,
)

__version__ = "0.1.0"

__all__ = [
    "Branch",
    "Load",
    "Posture",
    "SolverError",
    "Spectrum",
    "__version__",
    "continuation",
    "passive",
    "proprioceptive",
    "stability",
]
