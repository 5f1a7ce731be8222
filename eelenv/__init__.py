"""eelenv: posture selection of garden eels as solvers, a Gymnasium env and a benchmark.

The public API is re-exported here, and importing it registers ``GardenEel-v1``
with Gymnasium. Importing eelenv is light: NumPy, the posture core and
Gymnasium's registry only (no casadi, torch, stable_baselines3 or matplotlib).
"""

from .envs.registration import ENV_ID, register_envs
from .policies import shipped_model, shipped_model_path
from .posture import (
    Branch,
    Load,
    Posture,
    SolverError,
    Spectrum,
    continuation,
    optimal,
    optimal_sweep,
    passive,
    proprioceptive,
    stability,
)
from .scene import Scene

__version__ = "0.1.0"

# gym.make("GardenEel-v1") after `import eelenv`, and gym.make("eelenv:GardenEel-v1").
register_envs()

__all__ = [
    "ENV_ID",
    "Branch",
    "Load",
    "Posture",
    "Scene",
    "SolverError",
    "Spectrum",
    "__version__",
    "continuation",
    "optimal",
    "optimal_sweep",
    "passive",
    "proprioceptive",
    "register_envs",
    "shipped_model",
    "shipped_model_path",
    "stability",
]
