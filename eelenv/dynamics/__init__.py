"""Time stepping of the eel (docs/model.md §3–4): exact ZOH propagator of the linearised
relaxation, exponential integrator of the full one (its step model written once for
NumPy and CasADi in :mod:`~eelenv.dynamics.step_model`), counter-based noise, and the
per-scene step matrices. Never imports gymnasium (nor casadi at import).
"""

from .linear import LinearPropagator, linear_propagator
from .nonlinear import NonlinearPropagator, nonlinear_propagator
from .task import TaskDynamics, build_task

__all__ = [
    "LinearPropagator",
    "NonlinearPropagator",
    "TaskDynamics",
    "build_task",
    "linear_propagator",
    "nonlinear_propagator",
]
