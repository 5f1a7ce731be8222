"""The physics written once: the holding moment, the drag factor and the nonlinear step
model (eelenv.dynamics.step_model) against what each user computed before."""

from __future__ import annotations

import math

import numpy as np
import pytest

from eelenv.posture import spectral
from eelenv.posture.model import Load, holding_moment


def test_the_holding_moment_holds_the_shape_and_is_the_guesses_form():
    """M = R R F(θ) − κ satisfies (κ + M)'' = F with (κ + M)(1) = (κ + M)'(1) = 0, and
    equals the form the optimal-control guesses wrote, −κ(1) − ∫_σ¹ M' with
    M' = −κ' − ∫_σ¹ F, to rounding."""
    n = 40
    s = spectral.nodes(n)
    D = spectral.differentiation_matrix(n)
    R = spectral.tail_integration_matrix(n)
    th = math.pi / 2 - 1.1 * s + 0.7 * s**3
    ka = D @ th
    F = Load(drag=120.0, buoyancy=-3.0).force(th)
    M = holding_moment(F, ka)
    total = ka + M
    np.testing.assert_allclose(D @ (D @ total), F, rtol=0, atol=1e-7 * np.abs(F).max())
    assert abs(total[-1]) < 1e-12 and abs((D @ total)[-1]) < 1e-9 * np.abs(F).max()
    dm = -(D @ ka) - R @ F
    np.testing.assert_allclose(M, -ka[-1] - R @ dm, rtol=0, atol=1e-10 * np.abs(M).max())
    with pytest.raises(ValueError, match="force and kappa"):
        holding_moment(F, ka[:-1])


# -- the nonlinear step model, written once (eelenv.dynamics.step_model) -------------
from dataclasses import replace  # noqa: E402

from eelenv.dynamics import nonlinear, step_model  # noqa: E402
from eelenv.dynamics.task import build_task  # noqa: E402
from eelenv.tasks import scene_of  # noqa: E402


@pytest.fixture(scope="module")
def gusts_task():
    return build_task(scene_of("gusts"))


def _states(P, N, seed, amp=0.5):
    """Large random δθ (N, n), ∫₀^σ δM (N, n + 1) and a flow per column (N,)."""
    rng = np.random.default_rng(seed)
    return (amp * rng.standard_normal((N, P.n)), 0.2 * rng.standard_normal((N, P.n + 1)),
            0.3 * rng.standard_normal(N))


def _shared(P, x, QdM, d):
    """The shared NumPy form of one step (rows)."""
    return step_model.etd2rk(x, QdM, d[:, None], step_model.step_parts(P))


@pytest.mark.parametrize("backend", ["numpy", "numba"])
@pytest.mark.parametrize("buoyancy", [0.0, 40.0])
@pytest.mark.parametrize("N", [1, 5, nonlinear.KERNEL_COLUMNS + 3])
def test_the_propagator_steps_the_shared_form(gusts_task, backend, buoyancy, N):
    """The env's fast forms (the folded matrix products, the compiled kernel for at most
    KERNEL_COLUMNS columns) are the shared formula to rounding; a dropped term or
    sub-step would differ by far more (the step moves the state by > 1e-2)."""
    if backend == "numba":
        pytest.importorskip("numba")
    P0 = gusts_task.propagator
    load = Load(drag=P0.load.drag, buoyancy=buoyancy)
    P = nonlinear.nonlinear_propagator(P0.theta0, load, P0.dt, P0.substeps, backend=backend)
    x, QdM, d = _states(P, N, seed=N)
    want = _shared(P, x, QdM, d)
    out = np.empty((P.n, N))
    P.advance(x.T.copy(), QdM.T.copy(), d, out)  # (tol None: the base sub-steps)
    assert np.abs(want - x).max() > 1e-2
    np.testing.assert_allclose(out.T, want, rtol=0, atol=1e-12)


def test_the_casadi_instance_is_the_numpy_instance(gusts_task):
    """casadi_step is etd2rk on the CasADi namespace: the same numbers as on NumPy, and
    its Jacobian (CasADi's own differentiation) is the NumPy jvp's."""
    import casadi as ca

    t = gusts_task
    P = t.propagator
    f = step_model.casadi_step(t)
    rng = np.random.default_rng(1)
    x = 0.4 * rng.standard_normal((3, t.n))
    a = rng.uniform(-1, 1, (3, t.k))
    d = 0.3 * rng.standard_normal(3)
    QdM = a @ t.moment_integral.T
    want = _shared(P, x, QdM, d)
    xs, as_, ds = ca.SX.sym("x", t.n), ca.SX.sym("a", t.k), ca.SX.sym("d")
    J = ca.Function("J", [xs, as_, ds], [ca.jacobian(f(xs, as_, ds), ca.vertcat(xs, as_))])
    _, A, B = step_model.step_sensitivities(t, x, a, d)
    for i in range(3):
        got = np.asarray(f(x[i], a[i], d[i])).ravel()
        np.testing.assert_allclose(got, want[i], rtol=0, atol=1e-13)
        Ji = np.asarray(J(x[i], a[i], d[i]))
        np.testing.assert_allclose(Ji, np.hstack([A[i], B[i]]), rtol=0,
                                   atol=1e-12 * np.abs(Ji).max())


def test_the_jvp_is_the_derivative_of_the_shared_form(gusts_task):
    """etd2rk_jvp along random directions of (x, QdM) equals central differences of the
    NumPy form (O(h²) ≈ 1e-8 here), for directions given per copy or shared."""
    P = gusts_task.propagator
    parts = step_model.step_parts(P)
    N, r = 4, 3
    x, QdM, d = _states(P, N, seed=7, amp=0.3)
    rng = np.random.default_rng(8)
    dx = rng.standard_normal((N, P.n, r))
    dQ = rng.standard_normal((1, P.n + 1, r))
    val, J = step_model.etd2rk_jvp(x, QdM, d, parts, dx, dQ)
    np.testing.assert_array_equal(val, _shared(P, x, QdM, d))
    h = 1e-5
    for j in range(r):
        up = _shared(P, x + h * dx[:, :, j], QdM + h * dQ[:, :, j], d)
        dn = _shared(P, x - h * dx[:, :, j], QdM - h * dQ[:, :, j], d)
        fd = (up - dn) / (2 * h)
        assert np.abs(fd - J[:, :, j]).max() <= 1e-6 * np.abs(fd).max()
    # the same directions given per copy: the same tangents
    _, J2 = step_model.etd2rk_jvp(x, QdM, d, parts, dx, np.repeat(dQ, N, axis=0))
    np.testing.assert_array_equal(J2, J)


@pytest.mark.parametrize("scene", ["gusts", "default"])
def test_a_stack_of_batches_has_each_batchs_jacobians(gusts_task, scene):
    """step_jacobians on a horizon of states stacked (H, N, ·) gives, slice by slice, the
    Jacobians of step_sensitivities on that slice alone, bit for bit (the expert's plan
    is the same whether its horizon is differentiated at once or step by step), in the
    nonlinear and the linear (ZOH) mode."""
    t = gusts_task if scene == "gusts" else build_task(scene_of(scene))
    rng = np.random.default_rng(3)
    H, N = 4, 5
    x = 0.4 * rng.standard_normal((H, N, t.n))
    a = rng.uniform(-1, 1, (H, N, t.k))
    d = 0.3 * rng.standard_normal((H, N))
    A, B = step_model.step_jacobians(t, x, a, d)
    assert A.shape == (H, N, t.n, t.n) and B.shape == (H, N, t.n, t.k)
    for j in range(H):
        _, Aj, Bj = step_model.step_sensitivities(t, x[j], a[j], d[j])
        np.testing.assert_array_equal(A[j], Aj)
        np.testing.assert_array_equal(B[j], Bj)
    assert len({A[j].tobytes() for j in range(H)}) == (H if scene == "gusts" else 1)


def test_the_linear_parts_need_the_linear_mode(gusts_task):
    with pytest.raises(ValueError, match="nonlinear mode"):
        step_model.linear_parts(gusts_task)
    with pytest.raises(ValueError, match="neither"):
        step_model.step_sensitivities(replace(gusts_task, propagator=None), np.zeros(
            gusts_task.n), np.zeros(gusts_task.k), np.zeros(1))


def test_the_step_model_imports_casadi_only_when_its_casadi_instance_is_built():
    import subprocess
    import sys

    code = ("import sys, eelenv.dynamics.step_model, eelenv.dynamics.nonlinear\n"
            "print('casadi' in sys.modules)")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert run.stdout.split()[-1] == "False"
