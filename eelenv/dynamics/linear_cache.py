"""A scene's linear propagator (E, G_moment, g_flow), shipped for the default scene
and cached on disk for the others (:mod:`eelenv.cache`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..cache import key_of
from ..posture.model import Load
from ..scene import Scene
from .linear import linear_propagator

__all__ = ["DEFAULT_PROPAGATOR_FILE", "cached_linear_propagator", "propagator_key"]

Array = NDArray[np.float64]

#: The default scene's propagator, shipped (``python -m eelenv.data.make_base_posture``).
DEFAULT_PROPAGATOR_FILE = Path(__file__).resolve().parent.parent / "data" / "default_propagator.npz"


def propagator_key(scene: Scene) -> str:
    """The key of a scene's linear propagator: its base posture, resolution and step."""
    return key_of({"base": scene.base_key(), "n": scene.n, "dt": repr(scene.dt), "format": 1})


def cached_linear_propagator(scene: Scene, theta0: Array) -> tuple[Array, Array, Array]:
    """(E, G_moment, g_flow) of the linear propagator: shipped, cached or built.

    Through :func:`eelenv.cache.cached` (``linear-<key>.npz``): a file that fails the
    hash (edited, even under its own key, or damaged), has no hash, another key, other
    shapes or non-finite entries is reported with a :class:`RuntimeWarning` and
    rebuilt. The shipped file of the default scene is checked the same way.
    """
    from ..cache import cached

    key = propagator_key(scene)
    n = scene.n

    def decode(z: dict[str, Array]) -> tuple[Array, Array, Array]:
        E, G, g = (np.array(z[k], dtype=float) for k in ("E", "G_moment", "g_flow"))
        if not (E.shape == (n, n) and G.shape == (n, n + 1) and g.shape == (n,)):
            raise ValueError(f"shapes {E.shape}, {G.shape}, {g.shape} for n = {n}")
        if not (np.isfinite(E).all() and np.isfinite(G).all() and np.isfinite(g).all()):
            raise ValueError("non-finite entries")
        return E, G, g

    def build() -> tuple[Array, Array, Array]:
        P = linear_propagator(theta0, Load(drag=scene.drag, buoyancy=scene.buoyancy),
                              scene.dt)
        return P.E, P.G_moment, P.g_flow

    # the shipped file is the default scene's only
    shipped = [DEFAULT_PROPAGATOR_FILE] if key == propagator_key(Scene()) else []
    return cached("linear", key, build, decode=decode, shipped=shipped,
                  encode=lambda v: {"E": v[0], "G_moment": v[1], "g_flow": v[2]},
                  what="propagator", stacklevel=3)
