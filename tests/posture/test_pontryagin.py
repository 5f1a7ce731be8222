"""The collocation optimum against Pontryagin's necessary conditions (no bound active)."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("casadi")

from eelenv.posture.control import optimal  # noqa: E402
from eelenv.posture.model import Load  # noqa: E402
from eelenv.posture.pontryagin import pontryagin  # noqa: E402

INF = math.inf
UNBOUNDED = dict(curvature_bound=INF, moment_bound=INF, control_bound=INF)
S = np.linspace(0.0, 1.0, 1001)


@pytest.fixture(scope="module", params=[
    {"drag": 20.0, "alpha": INF},
    {"drag": 20.0, "alpha": 5.0},
    {"drag": 40.0, "buoyancy": 5.0, "alpha": 50.0, "target_angle": 2.8},
], ids=["hard-angle", "soft-angle", "buoyant-soft"])
def pair(request: pytest.FixtureRequest) -> tuple[dict, object, object]:
    kw = dict(request.param)
    drag = kw.pop("drag")
    colloc = optimal(drag, **kw, **UNBOUNDED)
    # The BVP starts from a plain arc, not from the collocation answer.
    bvp = pontryagin(drag, **kw)
    return request.param, colloc, bvp


def test_both_converge_to_an_unconstrained_optimum(pair) -> None:
    _, colloc, bvp = pair
    assert colloc.success, colloc.message
    assert bvp.success, bvp.message
    assert colloc.stats.active_nodes == {"curvature": 0, "moment": 0, "control": 0}


def test_cost_agrees(pair) -> None:
    case, colloc, bvp = pair
    rel = abs(colloc.cost - bvp.cost) / bvp.cost
    print(f"\n{case}: J collocation {colloc.cost:.12f}, Pontryagin {bvp.cost:.12f}, "
          f"relative difference {rel:.2e}")
    assert rel < 1e-6
    assert colloc.terminal_cost == pytest.approx(bvp.terminal_cost, rel=1e-6, abs=1e-12)


def test_shape_and_moment_agree(pair) -> None:
    _, colloc, bvp = pair
    a, b = colloc.at(S), bvp.at(S)
    err_theta = np.max(np.abs(a.theta - b.theta))
    print(f"\nmax |Δθ| = {err_theta:.2e}, max |Δx| = {np.max(np.abs(a.x - b.x)):.2e}, "
          f"max |ΔM| = {np.max(np.abs(a.moment - b.moment)):.2e}")
    assert err_theta < 1e-6
    assert np.max(np.abs(a.x - b.x)) < 1e-6 and np.max(np.abs(a.y - b.y)) < 1e-6
    assert np.max(np.abs(a.moment - b.moment)) < 1e-5 * max(1.0, np.max(np.abs(b.moment)))


def test_hamiltonian_is_constant(pair) -> None:
    """The problem is autonomous, so H is constant along the Pontryagin extremal."""
    case, _, bvp = pair
    sol = bvp.extra["sol"]
    Y = sol.sol(S)
    th, k, dk, M, dM, pth, pk, pdk, pM, pdM = Y
    eps = 0.01
    u = (pdk - pdM) / (2 * eps)
    load = Load(drag=case["drag"], buoyancy=case.get("buoyancy", 0.0))
    H = M ** 2 + eps * u ** 2 + pth * k + pk * dk + pdk * (load.force(th) - u) + pM * dM + pdM * u
    assert np.ptp(H) < 1e-5 * max(1.0, np.max(np.abs(H)))


def test_rejects_zero_eps() -> None:
    with pytest.raises(ValueError, match="eps"):
        pontryagin(10.0, eps=0.0)


@pytest.mark.parametrize("branch", ["forward", "reclining"])
def test_paper_scene_optima_are_pontryagin_extremals(branch: str) -> None:
    """At Λ_D = 300 with the paper bounds (𝒦 = 28, 𝒰 = 600) no bound is active on
    either branch, so both collocation optima must solve the unbounded BVP too.
    The forward BVP starts from a plain arc; the reclining one needs a reclining
    start (the collocation posture) to stay on its branch."""
    colloc = optimal(300.0, guess=branch)
    assert colloc.success and colloc.branch == branch
    assert colloc.stats.active_nodes == {"curvature": 0, "moment": 0, "control": 0}
    bvp = pontryagin(300.0, guess=colloc if branch == "reclining" else None)
    assert bvp.success, bvp.message
    assert bvp.branch == branch
    rel = abs(colloc.cost - bvp.cost) / bvp.cost
    err = np.max(np.abs(colloc.at(S).theta - bvp.at(S).theta))
    print(f"\nΛ_D = 300 {branch}: J {colloc.cost:.10f} vs {bvp.cost:.10f} "
          f"(rel {rel:.1e}), max |Δθ| = {err:.1e}")
    assert rel < 1e-6 and err < 1e-6
