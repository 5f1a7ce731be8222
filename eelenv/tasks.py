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
    # rung 7, reach: a head target per episode in the disc of radius 0.12 inside the
    # forward base's head (docs/ladder-reach.md); nonlinear dynamics with a held range
    # that allows the large motions (max_deviation 2) and error control loose enough to
    # stay within 5x of linear yet keep a full-scale step within 1e-2 rad of the
    # collocation reference (tools/reach_rung.py accuracy), cost = actuation + distance
    # (angle_weight 0), a clip that the far targets do not reach (their static optimum
    # costs up to ~14 c_ref, passive up to ~90 c_ref), and a current fluctuating by
    # 15 % (at 10 % the servo LQR scored 0.79, at 15 % 0.70: docs/ladder-reach.md)
    "reach": MappingProxyType({"branch": "forward", "flow_amplitude": 0.15,
                               "reach_radius": 0.11,
                               "reach_weight": 3e4, "angle_weight": 0.0,
                               "dynamics": "nonlinear", "substep_tol": 0.05,
                               "max_deviation": 2.0, "reward_clip": 100.0}),
})


def scene_of(name: str, **overrides: Any) -> Scene:
    """The scene named ``name`` with ``overrides`` (Scene fields) applied.

    Raises ``ValueError`` naming the scene for an unknown name, and naming the
    field for an unknown or invalid override.
    """
    if not isinstance(name, str) or name not in SCENES:
        raise ValueError(f"scene must be one of {list(SCENES)}, got {name!r}")
    return make_scene(**{**SCENES[name], **overrides})
