"""Named tasks: the scenes and the task ladder that everything refers to by name.

One definition of what "default", "forward" or "gusts" means; everything that takes
a scene name (``eelenv compare --scenes``, ``--tasks ladder``, ``training.train
--scene``, the shipped policies, the registered Gymnasium ids) looks it up here. A
scene is a :class:`~eelenv.scene.Scene` preset: its fields are overrides of the
``Scene`` defaults.

The **ladder** (:data:`LADDER`) is the benchmark's named set of tasks of rising
difficulty, each a registered Gymnasium id backed by one scene preset (the env
card, ``eelenv.envs.garden_eel``, has a paragraph per rung and docs/ladder.md the
measured leaderboard). ``gym.make(rung.id)`` is ``GardenEelEnv(**SCENES[rung.scene])``;
keyword arguments given to ``gym.make`` override the preset's fields.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from functools import cache
from types import MappingProxyType
from typing import Any

from .scene import Scene, make_scene
from .validation import check_choice

__all__ = ["EXPERT_KINDS", "LADDER", "REACHED", "Rung", "SCENES", "SUPERSEDED", "Superseded",
           "ladder_scenes", "named_expert", "preset_name", "published_ids", "rung_of", "scene_of",
           "superseded_of"]

#: Named scenes: Scene field overrides (read-only).
SCENES: Mapping[str, Mapping[str, Any]] = MappingProxyType({
    # the optimal reclining posture at Λ_D = 300 (unstable with M held fixed)
    "default": MappingProxyType({}),
    # the same on the forward-leaning branch (stable); its expert needs moments 15x
    # smaller (max |δM| 0.67 against 8), hence the actuator scale 1 (GardenEel-v1)
    "forward": MappingProxyType({"branch": "forward", "actuator_scale": 1.0}),
    # the unstable hold in nonlinear dynamics and a current twice as gusty: gusts push
    # the body out of the linear range (held range 1 rad, twice GardenEel-v1's), where
    # the nonlinear expert holds it longest. The automatic sub-steps (3) keep every
    # step of the motion within 2.7e-3 rad of the converged reference (docs/ladder.md);
    # error control (substep_tol 5e-3) would cost 3x for no need (15.9x linear vs 4.7x)
    "gusts": MappingProxyType({"dynamics": "nonlinear", "flow_amplitude": 0.2,
                               "max_deviation": 1.0}),
    # GardenEelGusts-v1: the same task with error control. The 3 fixed
    # sub-steps err by 2.7e-2 rad over a 5-step transient from 0.6 rad to 1.1 rad and
    # by up to 0.16 rad in one step of a random-action swing to the held range; with
    # substep_tol 5e-3 every step of those motions is within 4.1e-3 rad of the
    # collocation reference and their trajectories within 3.9e-3 (0.01: 7e-3 a step
    # but 1.1e-2 along one; 0.02: 1.8e-2 a step), at 1.3-1.9x v0's step (docs/ladder.md)
    "gusts-v1": MappingProxyType({"dynamics": "nonlinear", "flow_amplitude": 0.2,
                                  "max_deviation": 1.0, "substep_tol": 5e-3}),
    # the unstable hold with actuators 2.5x weaker than GardenEel-v1's: the bounds
    # |a| ≤ 1 bind at every gust, so constrained optimal control beats clipped
    # linear feedback
    "weak": MappingProxyType({"actuator_scale": 4.0}),
    # the unstable hold seen through two angle sensors only (no curvature): a policy
    # must estimate the shape from them (a Kalman filter does so exactly, docs/ladder.md)
    "sparse": MappingProxyType({"sense": "angle", "sensors": 2}),
    # GardenEelSparse-v1: the same two angle sensors as a body has them
    # noisy (σ 2 % of the held range: a quarter of the held signal's spread under
    # LQR, 0.08-0.12, and half its change in a step) and the current measured as the
    # speed of the step just taken, with noise 10 % of its spread, instead of the next
    # step's exact speed, so no filter reconstructs the state exactly
    "sparse-v1": MappingProxyType({"sense": "angle", "sensors": 2, "sensor_noise": 0.02,
                                   "flow_noise": 0.1, "flow_sensing": "last"}),
    # rung 7, reach: a head target per episode in the disc of radius 0.11 inside the
    # forward base's head (docs/ladder-reach.md); nonlinear dynamics with a held range
    # that allows the large motions (max_deviation 2) and error control (tol 0.02) that
    # keeps a step within 1e-2 rad of the collocation reference under full-scale and
    # random actions too (0.05 left 1.5e-2 on random-action states for 6 % less time:
    # docs/numerics.md; the 5x goal is not met either way), cost = actuation + distance
    # (angle_weight 0), a clip that the far targets do not reach (their static optimum
    # costs up to ~14 c_ref, passive up to ~90 c_ref), and a current fluctuating by
    # 15 % (at 10 % the servo LQR scored 0.79, at 15 % 0.70: docs/ladder-reach.md)
    "reach": MappingProxyType({"branch": "forward", "flow_amplitude": 0.15,
                               "reach_radius": 0.11,
                               "reach_weight": 3e4, "angle_weight": 0.0,
                               "dynamics": "nonlinear", "substep_tol": 0.02,
                               "max_deviation": 2.0, "reward_clip": 100.0}),
    # GardenEel-v0 as published (superseded by GardenEel-v1, kept makeable): the
    # unstable hold with the "cost" reward (−min(c/c_ref, C) a step, −C·(H − t + 1) on
    # the step that loses the posture) and actions twice v1's moment
    "default-v0": MappingProxyType({"actuator_scale": 20.0, "reward": "cost"}),
    # rung 6, Switch (docs/ladder-switch.md): start on the costly reclining optimum,
    # reach the cheap forward branch. Nonlinear; only an inadmissible shape ends an
    # episode. 8 wide actuators at scale 30 make the forward equilibrium cost 0.22 of
    # the reclining one (4: 0.45; width 0.15: none cheap found) and the transition
    # feasible within |a| ≤ 1 (baselines/switch.py's plan). A current fluctuating by
    # 5 % (10 %: the expert loses a quarter of the episodes on the seabed); the clip
    # 3 charges a grounded body 3× the reclining cost a step.
    "switch": MappingProxyType({
        "dynamics": "nonlinear", "termination": "admissible", "actuators": 8,
        "actuator_width": 0.25, "actuator_scale": 30.0, "max_deviation": 1.0,
        "flow_amplitude": 0.05, "reward_clip": 3.0, "substep_tol": 5e-3}),
})


@dataclass(frozen=True)
class Rung:
    """One task of the ladder.

    Attributes
    ----------
    id : str
        The registered Gymnasium id.
    scene : str
        Its preset, a key of :data:`SCENES`.
    title : str
        A few words: what the task is.
    hard : bool
        A hard rung must discriminate: the best of passive, proprioceptive and LQR
        scores at most 0.8 on it (passive 0, expert 1), measured in docs/ladder.md.
    expert : str
        Its expert, the score's 1 (one of :data:`EXPERT_KINDS`).
    """

    id: str
    scene: str
    title: str
    hard: bool
    expert: str

    def __post_init__(self) -> None:
        _check_expert(self.expert, self.id)


#: The experts a published task names (:attr:`Rung.expert`): "hedge", the hedging
#: linear hold (``eelenv.baselines.hedge``); "nmpc", receding-horizon optimal control
#: on the env's model (``eelenv.baselines.expert``); "switch", the Switch rung's
#: transition plan (``eelenv.baselines.switch``).
EXPERT_KINDS = ("hedge", "nmpc", "switch")


def _check_expert(expert: object, task: str) -> None:
    check_choice(expert, f"expert of {task}", EXPERT_KINDS)


#: The task ladder, easy to hard.
LADDER: tuple[Rung, ...] = (
    Rung("GardenEelForward-v0", "forward", "stable hold (forward-leaning optimum)", False,
         "hedge"),
    Rung("GardenEel-v1", "default", "unstable hold (reclining optimum)", False, "hedge"),
    Rung("GardenEelGusts-v0", "gusts", "gusts: nonlinear dynamics, strong current", True,
         "nmpc"),
    # v0 with error control: every step of a large motion within 1e-2 rad
    Rung("GardenEelGusts-v1", "gusts-v1", "gusts, accurate: v0 with error control", True,
         "nmpc"),
    Rung("GardenEelWeak-v0", "weak", "weak actuators: the bounds bind", True, "hedge"),
    # Not hard for LQR: it acts on a Kalman estimate, which two exact angle sensors make
    # exact (LQG; the separation principle), so LQR scores 0.9998 here as on
    # GardenEel-v1. Hard for policies without memory (docs/ladder.md).
    Rung("GardenEelSparse-v0", "sparse", "sparse sensing: two angle sensors", False, "hedge"),
    # v0 with sensors as a body has them: noisy, and the current known only after it acted
    Rung("GardenEelSparse-v1", "sparse-v1", "sparse, noisy sensing: the current measured late",
         False, "hedge"),
    Rung("GardenEelSwitch-v0", "switch", "switch: reclining to the cheaper forward branch", True,
         "switch"),
    Rung("GardenEelReach-v0", "reach", "reach: a head target drawn per episode", True, "nmpc"),
)


@dataclass(frozen=True)
class Superseded:
    """A published id that a newer version replaces, kept makeable as it was published
    (Gymnasium's convention: ``CartPole-v0`` stays beside ``-v1``), so that results
    published on it can be reproduced.

    Attributes
    ----------
    id : str
        The registered Gymnasium id.
    scene : str
        Its preset, a key of :data:`SCENES`.
    successor : str
        The id that replaces it.
    why : str
        What the successor changes, in one clause (the warning ``gym.make`` gives).
    expert : str
        Its expert (one of :data:`EXPERT_KINDS`), as :attr:`Rung.expert`.
    """

    id: str
    scene: str
    successor: str
    why: str
    expert: str

    def __post_init__(self) -> None:
        _check_expert(self.expert, self.id)


#: Published ids outside the ladder, superseded but kept (the env card's version table).
SUPERSEDED: tuple[Superseded, ...] = (
    Superseded("GardenEel-v0", "default-v0", "GardenEel-v1",
               "its reward lies in [0, 1] (v0 charges a lost posture up to -4000 on one "
               "step, which swamps value learning) and an action means half v0's moment",
               "hedge"),
)


def published_ids() -> tuple[str, ...]:
    """Every id eelenv has published: the ladder's, then the superseded ones."""
    return tuple(r.id for r in LADDER) + tuple(s.id for s in SUPERSEDED)


def superseded_of(scene: str) -> Superseded | None:
    """The superseded id whose preset is ``scene``, or None."""
    return next((s for s in SUPERSEDED if s.scene == scene), None)


#: The fraction of the rung's expert at which a learned policy has "reached" a rung:
#: the training aggregate's steps and seconds to it, and the leaderboard's note of the
#: rungs whose shipped policy stays below it.
REACHED = 0.9


def rung_of(key: str) -> Rung:
    """The rung whose id or scene name is ``key``; ``ValueError`` naming it otherwise."""
    for r in LADDER:
        if key in (r.id, r.scene):
            return r
    raise ValueError(f"no ladder rung {key!r}; the ladder is "
                     f"{[r.id for r in LADDER]} (scenes {[r.scene for r in LADDER]})")


def ladder_scenes() -> list[str]:
    """The scene names of the ladder's rungs, easy to hard."""
    return [r.scene for r in LADDER]


def preset_name(scene: Scene) -> str | None:
    """The name of the preset of :data:`SCENES` that ``scene`` is, or None."""
    for name in SCENES:
        try:
            if scene_of(name) == scene:
                return name
        except ValueError:  # a preset that cannot be built here is not this scene
            continue
    return None


def named_expert(scene: Scene) -> str | None:
    """The expert (:data:`EXPERT_KINDS`) that the published task whose preset is
    ``scene`` names (:attr:`Rung.expert`, :attr:`Superseded.expert`), or None for a
    scene that is no published task's preset."""
    return _named_experts().get(scene)


@cache
def _named_experts() -> dict[Scene, str]:
    """Every published task's preset scene and its expert (built once)."""
    return {scene_of(task.scene): task.expert for task in LADDER + SUPERSEDED}


def scene_of(name: str, **overrides: Any) -> Scene:
    """The scene named ``name`` with ``overrides`` (Scene fields) applied.

    Raises ``ValueError`` naming the scene for an unknown name, and naming the
    field for an unknown or invalid override.
    """
    if not isinstance(name, str) or name not in SCENES:
        raise ValueError(f"scene must be one of {list(SCENES)}, got {name!r}")
    return make_scene(**{**SCENES[name], **overrides})
