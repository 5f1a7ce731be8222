"""The physics core: equilibrium shapes, optimal control, continuation, stability.

Never imports gymnasium; casadi is imported only by the optimal-control solver.
"""

from .continuation import Branch, continuation
from .equilibrium import equilibrium, passive, proprioceptive
from .model import Load, linearised_system
from .result import Posture, PostureSample, SolverError, branch_label
from .stability import Spectrum, stability

__all__ = [
    "Branch",
    "Load",
    "Posture",
    "PostureSample",
    "SolverError",
    "Spectrum",
    "branch_label",
    "continuation",
    "equilibrium",
    "linearised_system",
    "passive",
    "proprioceptive",
    "stability",
]
