"""Baseline controllers for GardenEel-v0 and the scoring harness (SPEC §5).

``from eelenv.baselines import LQR, MPC, Passive, Proprioceptive, QuasiStaticExpert,
evaluate, compare``. casadi is imported only by MPC and QuasiStaticExpert.
"""

from .compare import compare
from .controllers import LQR, MPC, Passive, Proprioceptive, QuasiStaticExpert
from .scoring import DEFAULT_SEEDS, TRAIN_SEEDS, Score, as_policy, evaluate, normalise, tune

__all__ = ["DEFAULT_SEEDS", "LQR", "MPC", "Passive", "Proprioceptive", "QuasiStaticExpert",
           "Score", "TRAIN_SEEDS", "as_policy", "compare", "evaluate", "normalise", "tune"]
