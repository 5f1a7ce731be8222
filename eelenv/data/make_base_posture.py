"""Regenerate the default scene's shipped files (needs casadi).

    python -m eelenv.data.make_base_posture

Writes, next to this script,

* ``default_base.npz`` — the default base posture (the optimal reclining posture at
  Λ_D = 300, Λ_B = 0, θ* = π, paper bounds) sampled on the Chebyshev nodes of
  ``eelenv.scene.STORE_RESOLUTION``: σ, θ₀, κ₀, M₀, u₀ and its parameters;
* ``default_propagator.npz`` — the exact linear propagator of the default scene
  (E, G_moment, g_flow at the default n and dt), so that ``gym.make`` of the
  default scene imports neither casadi nor scipy;
* ``bases/base-<key>.npz`` — the base posture of every other published task whose
  base differs from the default one (the forward branch), so that ``gym.make`` of
  any published id needs no casadi.

``tests/test_scene.py`` checks both against a fresh solve and build.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from eelenv.dynamics.linear import linear_propagator
from eelenv.dynamics.linear_cache import DEFAULT_PROPAGATOR_FILE, propagator_key
from eelenv.io import atomic_write_npz
from eelenv.scene import DEFAULT_BASE_FILE, SHIPPED_BASES, Scene, solve_base_posture


def other_bases() -> dict[str, Scene]:
    """base key -> a published task's scene, for every base other than the default."""
    from eelenv.tasks import LADDER, SUPERSEDED, scene_of

    out: dict[str, Scene] = {}
    for r in (*LADDER, *SUPERSEDED):
        sc = scene_of(r.scene)
        if sc.base_key() != Scene().base_key():
            out.setdefault(sc.base_key(), sc)
    return out


def main() -> None:
    for key, sc in other_bases().items():
        base, posture = solve_base_posture(sc)
        print(posture.summary())
        SHIPPED_BASES.mkdir(exist_ok=True)
        base.save(SHIPPED_BASES / f"base-{key}.npz")
        print(f"wrote {SHIPPED_BASES / f'base-{key}.npz'}")
    scene = Scene()
    base, posture = solve_base_posture(scene)
    print(posture.summary())
    base.save(DEFAULT_BASE_FILE)
    theta0 = base.resample(scene.n)[0]
    P = linear_propagator(theta0, scene.load, scene.dt)
    path = Path(DEFAULT_PROPAGATOR_FILE)
    # checked .npz (SHA-256 in the zip comment), as the loader requires
    atomic_write_npz(path, {"key": np.array(propagator_key(scene)), "E": P.E,
                            "G_moment": P.G_moment, "g_flow": P.g_flow})
    print(f"wrote {DEFAULT_BASE_FILE} and {path}")


if __name__ == "__main__":
    main()
