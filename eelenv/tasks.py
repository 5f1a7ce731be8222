"""Named tasks: the scenes the comparison, training and the tests refer to by name.

One definition of what "default" or "forward" means; everything that takes a scene
name (``eelenv compare --scenes``, ``training.train --scene``, the shipped policies)
looks it up here. A task is a :class:`~eelenv.scene.Scene` preset: its fields are
overrides of the ``Scene`` defaults.
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType
from typing import Any

from .scene import Scene, make_scene

__all__ = ["SCENES", "scene_of"]

#: Named scenes: Scene field overrides (read-only).
SCENES: Mapping[str, Mapping[str, Any]] = MappingProxyType({
    # the optimal reclining posture at Λ_D = 300 (unstable with M held fixed)
    "default": MappingProxyType({}),
    # the same on the forward-leaning branch (stable); its expert needs moments 15x
    # smaller (max |δM| 0.67 against 8), hence the actuator scale 1 (GardenEel-v1)
    "forward": MappingProxyType({"branch": "forward", "actuator_scale": 1.0}),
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


def scene_of(name: str, **overrides: Any) -> Scene:
    """The scene named ``name`` with ``overrides`` (Scene fields) applied.

    Raises ``ValueError`` naming the scene for an unknown name, and naming the
    field for an unknown or invalid override.
    """
    if not isinstance(name, str) or name not in SCENES:
        raise ValueError(f"scene must be one of {list(SCENES)}, got {name!r}")
    return make_scene(**{**SCENES[name], **overrides})
