"""Baseline controllers for GardenEel-v1 and the scoring harness (docs/model.md §5).

``from eelenv.baselines import LQR, MPC, Passive, Proprioceptive, QuasiStaticExpert,
evaluate, compare``. casadi is imported only by MPC, Expert, Hedge and QuasiStaticExpert.
"""

from .compare import compare
from .controllers import LQR, MPC, NotApplicable, Passive, Proprioceptive, QuasiStaticExpert
from .expert import Expert
from .hedge import Hedge
from .scoring import (
           DEFAULT_SEEDS,
           TRAIN_SEEDS,
           Score,
           as_policy,
           bootstrap_ci,
           evaluate,
           normalise,
           tune,
)

__all__ = ["DEFAULT_SEEDS", "Expert", "Hedge", "LQR", "MPC", "NotApplicable", "Passive",
           "Proprioceptive", "QuasiStaticExpert", "Score", "TRAIN_SEEDS", "as_policy",
           "bootstrap_ci", "compare", "evaluate", "normalise", "tune"]
