"""The physics core: equilibrium shapes, optimal control, continuation, stability.

Never imports gymnasium; casadi is imported only when an optimal-control problem
is built or solved (inside ``optimal``), not by importing this package.
"""

from .continuation import Branch, continuation
from .control import optimal, optimal_sweep
from .equilibrium import equilibrium, passive, proprioceptive
from .model import Load, linearised_system
from .pontryagin import pontryagin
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
    "optimal",
    "optimal_sweep",
    "passive",
    "pontryagin",
    "proprioceptive",
    "stability",
]
