"""Time stepping: exact propagator, exponential integrator, stability verdicts
(docs/model.md §3)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg as sla

from eelenv.dynamics import linear_propagator, nonlinear_propagator
from eelenv.dynamics.linear import expm_stiff
from eelenv.dynamics.noise import key_from_seed, normals
from eelenv.dynamics.nonlinear import auto_substeps
from eelenv.posture import passive, proprioceptive, spectral, stability
from eelenv.posture.model import Load, integral_operators

N = 24
DT = 0.005


@pytest.fixture(scope="module")
def passive300():
    p = passive(300.0)
    return p, p.at(spectral.nodes(N)).theta, Load(drag=300.0)


def radau_iia(L: np.ndarray, c: np.ndarray, y0: np.ndarray, T: float, steps: int) -> np.ndarray:
    """Fixed-step 3-stage Radau IIA (order 5, L-stable) for y' = L y + c: an
    independent reference, fine steps instead of an exponential."""
    s6 = math.sqrt(6.0)
    A = np.array([[(88 - 7 * s6) / 360, (296 - 169 * s6) / 1800, (-2 + 3 * s6) / 225],
                  [(296 + 169 * s6) / 1800, (88 + 7 * s6) / 360, (-2 - 3 * s6) / 225],
                  [(16 - s6) / 36, (16 + s6) / 36, 1 / 9]])
    h, m = T / steps, L.shape[0]
    lu = sla.lu_factor(np.eye(3 * m) - h * np.kron(A, L))
    hc = h * np.kron(A.sum(axis=1), c)
    y = y0.copy()
    for _ in range(steps):
        y = sla.lu_solve(lu, np.tile(y, 3) + hc)[-m:]
    return y


@pytest.mark.parametrize("buoyancy", [0.0, 20.0])
def test_linear_propagator_matches_fine_step_reference(passive300, buoyancy):
    """Several steps with a changing moment and flow: the exact ZOH step (with the
    jump of φ = δθ + ∫δM at each step boundary) against Radau IIA at dt/100; with
    buoyancy too, so both terms of q are checked."""
    if buoyancy:
        load = Load(drag=300.0, buoyancy=buoyancy)
        theta0 = passive(300.0, buoyancy).at(spectral.nodes(N)).theta
    else:
        _, theta0, load = passive300
    s = spectral.nodes(N)
    P = linear_propagator(theta0, load, DT)
    # The reference generator is assembled here from the equation, not from
    # Load.linear_coefficient: q = −∂F/∂θ(θ₀) = Λ_B sin θ₀ + Λ_D sin 2θ₀ and
    # f = ∂F/∂Λ_D δΛ_D = −sin²θ₀ δΛ_D (docs/model.md §3), with the relaxation
    # K ∂_t v = (−I − diag(q) K) v + forcing and δθ = K v (model.integral_operators).
    q = load.buoyancy * np.sin(theta0) + load.drag * np.sin(2 * theta0)
    K = integral_operators(N, "free")[0]
    A = -np.eye(N + 1) - q[:, None] * K
    L = np.linalg.solve(K[1:, 1:].T, A[1:, 1:].T).T
    B = np.column_stack([A[1:, 0] - L @ K[1:, 0], np.eye(N)])
    Q = spectral.integration_matrix(N)
    x = x_ref = 0.05 * np.sin(0.5 * np.pi * s[1:])
    for j, (amp, d) in enumerate([(3.0, 0.2), (-2.0, -0.1), (1.0, 0.05)]):
        dM = amp * np.exp(-((s - 0.3 - 0.2 * j) ** 2) / 0.04)
        x = P.step(x, dM, d)
        QdM = Q @ dM
        h = q * QdM - load.drag * np.sin(theta0) ** 2 * d
        x_ref = radau_iia(L, B @ h, x_ref + QdM[1:], DT, 100) - QdM[1:]
        assert np.max(np.abs(x - x_ref)) < 1e-10
        assert np.max(np.abs(x)) > 1e-2  # the comparison is not between zeros


def test_expm_stiff_known_answers():
    rng = np.random.default_rng(0)
    A = rng.standard_normal((6, 6))
    assert np.allclose(expm_stiff(A), sla.expm(A), rtol=1e-13, atol=1e-14)
    # A stiff diagonal-plus-nilpotent matrix with a closed-form exponential.
    Z = np.array([[-1.0, 1.0], [0.0, -1e6]])
    exact = np.array([[math.exp(-1.0), (math.exp(-1.0) - 0.0) / (1e6 - 1.0)], [0.0, 0.0]])
    assert np.allclose(expm_stiff(Z), exact, rtol=1e-12, atol=1e-300)


def _stiff_nonnormal(seed=1):
    """Z = S diag(λ) S⁻¹ with slow and stiff λ and a non-orthogonal S: e^Z = S e^Λ S⁻¹
    exactly, and its Schur form couples the two parts (‖T₁₂‖ ~ 1e4)."""
    rng = np.random.default_rng(seed)
    lam = np.array([0.3, -0.5, -2.0, -5.0, -50.0, -200.0, -1e3, -1e4])
    S = (np.linalg.qr(rng.standard_normal((8, 8)))[0]
         @ (np.eye(8) + 0.5 * np.triu(rng.standard_normal((8, 8)), 1)))
    Si = np.linalg.inv(S)
    return S @ np.diag(lam) @ Si, S @ np.diag(np.exp(lam)) @ Si


def test_expm_stiff_schur_path_against_the_eigen_decomposition():
    """Four eigenvalues above the stiff cut and four below: the Schur path with the
    Sylvester off-diagonal block X. Reference e^Z = S e^Λ S⁻¹ (independent of both
    expm_stiff and scipy); 2.7e-13 relative measured (scipy.linalg.expm: 4.0e-13)."""
    from eelenv.dynamics.linear import STIFF_CUT

    Z, exact = _stiff_nonnormal()
    _, _, k = sla.schur(Z, output="real", sort=lambda re, im: re > STIFF_CUT)
    assert k == 4  # the split path, not the plain-expm shortcut
    F = expm_stiff(Z)
    scale = np.abs(exact).max()
    assert np.abs(F - exact).max() < 3e-12 * scale
    assert np.abs(F - sla.expm(Z)).max() < 3e-12 * scale
    # Identities of the exponential: e^{Z/2} e^{Z/2} = e^Z and Z e^Z = e^Z Z
    # (8e-14 and 1e-15 relative measured), d/dt e^{tZ} = Z e^{tZ} at t = 1.
    H = expm_stiff(Z / 2)
    assert np.abs(H @ H - F).max() < 1e-12 * scale
    assert np.abs(Z @ F - F @ Z).max() < 1e-12 * np.abs(Z).max() * scale
    # The split is exact for any cut, also where e^{T₂₂} is not negligible (there the
    # −T₁₂ e^{T₂₂} term of the Sylvester right-hand side matters).
    for cut in (-3.0, 0.0):
        assert np.abs(expm_stiff(Z, cut=cut) - exact).max() < 3e-12 * scale
    h = 1e-4
    dF = (expm_stiff((1 + h) * Z) - expm_stiff((1 - h) * Z)) / (2 * h)
    slow = np.abs(Z @ F).max()
    assert np.abs(dF - Z @ F).max() < 1e-6 * slow


def test_propagator_is_a_semigroup(passive300):
    _, theta0, load = passive300
    P1 = linear_propagator(theta0, load, DT)
    P2 = linear_propagator(theta0, load, 2 * DT)
    assert np.allclose(P1.E @ P1.E, P2.E, rtol=0, atol=5e-12)
    # Constant input over two steps = one step of twice the length.
    s = spectral.nodes(N)
    dM = np.cos(s)
    x = 0.1 * s[1:]
    assert np.allclose(P1.step(P1.step(x, dM, 0.3), dM, 0.3), P2.step(x, dM, 0.3),
                       rtol=0, atol=5e-11)


def test_no_subnormals_in_propagator(passive300):
    _, theta0, load = passive300
    P = linear_propagator(theta0, load, DT)
    for M in (P.E, P.G_moment, P.g_flow):
        a = np.abs(M[M != 0])
        assert a.size == 0 or a.min() > 1e-290
        assert not (np.abs(M.astype(np.float32)[M.astype(np.float32) != 0])
                    < np.finfo(np.float32).tiny).any()


@pytest.mark.parametrize("dynamics", ["linear", "nonlinear"])
def test_no_subnormals_in_the_step_matrices_the_envs_use(dynamics):
    from eelenv.dynamics.task import build_task
    from eelenv.scene import Scene

    task = build_task(Scene(dynamics=dynamics))
    mats = [task.single_layout.matrix, task.batch_layout.matrix]
    if task.propagator is not None:
        mats += [task.propagator._S1, task.propagator._S2]
    for M in mats:
        a = np.abs(M[M != 0])
        assert a.min() > 1e-290


def test_nonlinear_agrees_with_linear_to_second_order(passive300):
    _, theta0, load = passive300
    s = spectral.nodes(N)
    Pl = linear_propagator(theta0, load, DT)
    Pn = nonlinear_propagator(theta0, load, DT, 4)
    x0 = np.sin(0.5 * np.pi * s[1:])
    dM = np.exp(-((s - 0.5) ** 2) / 0.04)
    errs = []
    for eps in (1e-2, 5e-3, 2.5e-3):
        xl = Pl.step(eps * x0, eps * dM, eps)
        xn = Pn.step(eps * x0, eps * dM, eps)[0]
        errs.append(np.max(np.abs(xl - xn)))
    assert errs[0] > 1e-7  # the nonlinear remainder is really there
    for a, b in zip(errs, errs[1:]):
        assert b / a == pytest.approx(0.25, abs=0.02)


def _etd2rk_reference(P, x, dM, d):
    """ETD2RK written out from the model's F and the propagator's E, P₁, P₂ on rows,
    with none of the stepper's folding (an independent check of its algebra)."""
    load, Q = P.load, P.Q
    QdM = dM @ Q.T
    phi = np.hstack([np.zeros((x.shape[0], 1)), x]) + QdM

    def h(phi):
        dth = phi - QdM
        theta = P.theta0 + dth
        return (load.force(theta) - load.force(P.theta0)
                + (load.drag * d)[:, None] * Load.dforce_dparam(theta, "drag")
                + P.q * phi)

    for _ in range(P.substeps):
        h0 = h(phi)
        a = phi[:, 1:] @ P.E.T + h0 @ P.P1.T
        a = np.hstack([np.zeros((x.shape[0], 1)), a])
        phi = a.copy()
        phi[:, 1:] += (h(a) - h0) @ P.P2.T
    return phi[:, 1:] - QdM[:, 1:]


@pytest.mark.parametrize("buoyancy", [0.0, -20.0])
def test_nonlinear_step_matches_a_plain_etd2rk(passive300, buoyancy):
    _, theta0, load = passive300
    load = load.replace(buoyancy=buoyancy)
    s = spectral.nodes(N)
    rng = np.random.default_rng(3)
    P = nonlinear_propagator(theta0, load, DT, 3)
    x = 0.4 * rng.standard_normal((5, 1)) * np.sin(0.5 * np.pi * s[1:])[None]
    dM = rng.standard_normal((5, 1)) * np.exp(-((s - 0.5) ** 2) / 0.04)[None]
    d = rng.uniform(-0.5, 0.7, 5)
    got = P.step(x, dM, d)
    ref = _etd2rk_reference(P, x, dM, d)
    assert np.max(np.abs(got - ref)) < 1e-11 * max(1.0, np.max(np.abs(ref)))
    assert np.max(np.abs(got - x)) > 1e-3  # the step really moves the shape


def test_a_non_finite_shape_does_not_poison_later_steps(passive300):
    """The stepper keeps buffers per batch size; a NaN in one call must not leak
    into the next."""
    _, theta0, load = passive300
    s = spectral.nodes(N)
    P = nonlinear_propagator(theta0, load, DT, 2)
    x = 0.1 * np.sin(0.5 * np.pi * s[1:])[None]
    dM = np.zeros((1, N + 1))
    before = P.step(x, dM, 0.0)
    bad = x.copy()
    bad[0, 3] = np.nan
    assert not np.isfinite(P.step(bad, dM, 0.0)).all()
    np.testing.assert_array_equal(P.step(x, dM, 0.0), before)


def test_cos_coefficients_are_the_force():
    rng = np.random.default_rng(0)
    theta = rng.uniform(-4, 4, 50)
    for drag, buoyancy in [(0.0, 0.0), (300.0, 0.0), (12.5, -45.0), (1e4, 3.0)]:
        load = Load(drag=drag, buoyancy=buoyancy)
        c0, c1, c2 = load.cos_coefficients()
        c = np.cos(theta)
        assert np.allclose(c0 + c1 * c + c2 * c * c, load.force(theta),
                           rtol=0, atol=1e-12 * max(1.0, drag))


def test_nonlinear_large_kick_is_stable_and_converges(passive300):
    """A 2-rad kick: stays finite and converges in the number of sub-steps."""
    _, theta0, load = passive300
    s = spectral.nodes(N)
    x0 = -2.0 * np.sin(0.5 * np.pi * s[1:])[None]
    out = {}
    auto = auto_substeps(load, DT, 0.1)
    assert auto == 2
    for m in (auto, 12, 48):
        P = nonlinear_propagator(theta0, load, DT, m)
        x = x0.copy()
        for _ in range(40):
            x = P.step(x, np.zeros((1, N + 1)), np.array([0.3]))
        out[m] = x[0]
        assert np.isfinite(x).all()
    assert np.max(np.abs(out[12] - out[48])) < 1e-6
    assert np.max(np.abs(out[auto] - out[48])) < 1e-5
    # The kick is large: the shape ends far from the base (another equilibrium).
    assert np.max(np.abs(out[48])) > 1.0


def _rate_from_run(theta0, load, propagate, steps_a, steps_b):
    s = spectral.nodes(N)
    x = 1e-6 * np.sin(0.5 * np.pi * s[1:])
    norms = []
    for _ in range(steps_b + 1):
        norms.append(np.linalg.norm(x))
        x = propagate(x)
    return math.log(norms[steps_b] / norms[steps_a]) / ((steps_b - steps_a) * DT)


@pytest.mark.parametrize("kind", ["passive", "proprioceptive"])
def test_relaxation_or_growth_at_the_leading_eigenvalue(kind):
    """Zero action, no flow: the deviation decays (stable) or grows (unstable) at the
    rate of the leading eigenvalue of posture.stability — measured, not assumed."""
    if kind == "passive":
        p, drag = passive(300.0), 300.0
    else:
        p, drag = proprioceptive(60.0), 60.0
    lam = stability(p).leading
    assert abs(lam.imag) < 1e-9
    load = Load(drag=drag)
    theta0 = p.at(spectral.nodes(N)).theta
    P = linear_propagator(theta0, load, DT)
    zero = np.zeros(N + 1)
    a, b = (10, 20) if lam.real < 0 else (60, 100)
    rate = _rate_from_run(theta0, load, lambda x: P.step(x, zero, 0.0), a, b)
    assert rate == pytest.approx(lam.real, rel=1e-3)
    Pn = nonlinear_propagator(theta0, load, DT, 2)
    rate_n = _rate_from_run(theta0, load, lambda x: Pn.step(x, zero[None], 0.0)[0], a, b)
    assert rate_n == pytest.approx(lam.real, rel=1e-3)
    # The verdicts measured for this project (see the report): passive stable,
    # proprioceptive at Λ̄_D = 60 unstable with M held fixed.
    assert (lam.real < 0) == (kind == "passive")


def test_counter_based_noise_is_per_copy():
    k4 = key_from_seed(np.arange(4))
    k1 = key_from_seed(np.array([2]))
    ep = np.zeros(4, np.uint64)
    a = normals(k4, ep, 0, 0, 50)
    b = normals(k1, ep[:1], 0, 10, 20)
    assert np.array_equal(a[2, 10:30], b[0])
    z = normals(key_from_seed(np.array([7])), np.zeros(1, np.uint64), 0, 0, 20000)[0]
    assert abs(z.mean()) < 0.03 and abs(z.std() - 1) < 0.02
    assert not np.array_equal(a[0], a[1])


# -- accuracy for large motions: error control against an independent reference ------
def _kick_run(substep_tol, substeps=None, steps=30, amp=-0.8):
    """The passive filament at Λ_D = 300 kicked by amp·sin(πσ/2): a large transient
    (the body swings ~3 rad). Returns the env's δθ per step and the reference's."""
    from eelenv.dynamics.reference import CollocationReference
    from eelenv.envs.garden_eel import GardenEelEnv

    kw = {"base": "passive", "drag": 300.0, "dynamics": "nonlinear", "flow_amplitude": 0.0,
          "init_amplitude": 0.0, "max_deviation": 10.0, "substeps": substeps,
          "substep_tol": substep_tol}
    env = GardenEelEnv(**kw)
    n = env.task.n
    x0 = amp * np.sin(0.5 * np.pi * spectral.nodes(n)[1:])
    env.reset(seed=0, options={"dtheta": x0})
    got = []
    for _ in range(steps):
        env.step(np.zeros(env.task.k))
        got.append(env.dtheta)
    sc = env.scene
    ref = CollocationReference.for_task(env.task, m=32)
    y, want = ref.from_env(x0), []
    for _ in range(steps):
        y = ref.advance(y, np.zeros(sc.actuators), 0.0)
        want.append(ref.to_env(y, n))
    return np.array(got), np.array(want), env.task.propagator


@pytest.mark.slow
def test_error_control_keeps_a_large_transient_within_1e_2_rad():
    """During the transient (every step, not only after it settles), error control
    at DEFAULT_TOL stays within 1e-2 rad of the collocation/Radau reference, while
    the stability rule's 2 fixed sub-steps are off by more than 0.1 rad; the env at
    fine fixed sub-steps converges to the reference at second order."""
    from eelenv.dynamics.nonlinear import DEFAULT_TOL

    got, want, prop = _kick_run(substep_tol=DEFAULT_TOL)
    assert np.abs(want).max() > 2.5  # a large motion indeed
    err = np.abs(got - want).max()
    assert err < 1e-2 and prop.refinements > 0
    fixed, _, _ = _kick_run(substep_tol=None, substeps=2)
    assert np.abs(fixed - want).max() > 0.1
    e64 = np.abs(_kick_run(None, 64)[0] - want).max()
    e256 = np.abs(_kick_run(None, 256)[0] - want).max()
    assert e256 < 1e-4 and 12 < e64 / e256 < 20  # order 2: ×16 per ×4 sub-steps


def test_error_control_is_decided_per_copy():
    """A batched copy in a large transient is refined alone: each copy equals the
    single env started the same way (to round-off: the single env folds c₂(1 + d)
    into a scalar), whether or not its neighbour needs refinement."""
    from eelenv.envs.garden_eel import GardenEelEnv
    from eelenv.envs.vector import GardenEelVectorEnv

    kw = {"base": "passive", "drag": 300.0, "dynamics": "nonlinear", "flow_amplitude": 0.05,
          "init_amplitude": 0.0, "max_deviation": 10.0, "substep_tol": 5e-3}
    venv = GardenEelVectorEnv(num_envs=2, **kw)
    n = venv.task.n
    s = spectral.nodes(n)[1:]
    starts = np.vstack([-0.8 * np.sin(0.5 * np.pi * s), 0.01 * np.sin(0.5 * np.pi * s)])
    venv.reset(seed=5, options={"dtheta": starts})
    singles = []
    for i in range(2):
        e = GardenEelEnv(**kw)
        e.reset(seed=5 + i, options={"dtheta": starts[i]})
        singles.append(e)
    for _ in range(12):
        venv.step(np.zeros((2, 4)))
        for i, e in enumerate(singles):
            e.step(np.zeros(4))
            np.testing.assert_allclose(venv.dtheta[i], e.dtheta, rtol=0, atol=1e-12)
    assert venv.task.propagator.refinements > 0
    assert singles[0].task.propagator.refinements == venv.task.propagator.refinements
    assert singles[1].task.propagator.refinements == 0  # the small one never refines


# -- task matrices written from their formulas (mutation-testing survivors) ----------
def test_start_shapes_are_the_documented_sine_modes(named_scene, task_of):
    """init_shapes[j−1] = sin((j − ½)πσ)/j · A/√Σ1/j² on σ_1 … σ_n: each meets the
    linearised boundary conditions δθ(0) = 0 and δθ'(1) = 0."""
    task = task_of(named_scene("default"))
    s = spectral.nodes(task.n)
    j = np.arange(1, task.scene.init_modes + 1)
    amp = task.scene.init_amplitude / math.sqrt(np.sum(1.0 / j ** 2))
    want = np.array([np.sin((k - 0.5) * np.pi * s[1:]) / k * amp for k in j])
    np.testing.assert_allclose(task.init_shapes, want, rtol=1e-12, atol=1e-15)
    D = spectral.differentiation_matrix(task.n)
    for shape in task.init_shapes:
        full = np.r_[0.0, shape]
        assert abs((D @ full)[-1]) < 1e-6 * np.abs(D @ full).max()


@pytest.mark.parametrize("d", [0.0, 0.3])
def test_nonlinear_drag_force_is_the_quadrature_of_sin_squared(named_scene, task_of, d):
    """Nonlinear mode: Λ_D(1 + d) ∫ sin²θ dσ, here by Clenshaw–Curtis on the task's
    nodes with θ(0) = π/2, at the base and for a perturbed shape."""
    task = task_of(named_scene("default", dynamics="nonlinear"))
    w = spectral.quadrature_weights(task.n)
    for x in (np.zeros(task.n), 0.2 * np.sin(0.5 * np.pi * spectral.nodes(task.n)[1:])):
        theta = task.theta0 + np.r_[0.0, x]
        want = 300.0 * (1 + d) * (w @ np.sin(theta) ** 2)
        assert float(task.drag_force(x, d)) == pytest.approx(want, rel=1e-12)


def test_a_cached_propagator_is_reused_without_a_warning(tmp_path, monkeypatch):
    """A second build of a non-default scene reads the cache file the first wrote:
    no RuntimeWarning (a valid file must not be reported as corrupt) and equal
    matrices."""
    import warnings

    from eelenv.dynamics.task import build_task
    from eelenv.scene import Scene

    monkeypatch.setenv("EELENV_CACHE", str(tmp_path))
    scene = Scene(base="passive", dt=0.02)
    first = build_task(scene)
    files = sorted(tmp_path.glob("linear-*.npz"))
    assert len(files) == 1
    stamp = files[0].stat().st_mtime_ns
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        again = build_task(scene)
    assert files[0].stat().st_mtime_ns == stamp  # read, not rewritten
    np.testing.assert_array_equal(first.step_matrix_T, again.step_matrix_T)


def test_actuated_step_matches_the_collocation_reference():
    """One nonlinear step with the actuators on (a = ±0.5) against the independent
    collocation/Radau reference of eelenv.dynamics.reference, which writes the
    actuator moments and their derivatives from their formula. The ETD2RK error
    falls with the sub-steps: 0.030 / 4.6e-4 / 3.8e-5 rad for 1 / 8 / 64 measured
    (1 is what ``auto_substeps`` picks here; ``substep_tol`` is the remedy)."""
    from eelenv.dynamics.reference import CollocationReference
    from eelenv.envs.garden_eel import GardenEelEnv

    kw = dict(base="passive", drag=300.0, dynamics="nonlinear", flow_amplitude=0.0,
              init_amplitude=0.0, max_deviation=10.0)
    a = np.array([0.5, -0.5, 0.5, -0.5], np.float32)
    err = {}
    for substeps in (1, 8, 64):
        env = GardenEelEnv(substeps=substeps, **kw)
        n = env.task.n
        env.reset(seed=0, options={"dtheta": np.zeros(n), "flow": 0.0})
        env.step(a)
        if substeps == 1:
            ref = CollocationReference.for_task(env.task, m=48)
            want = ref.to_env(ref.advance(ref.from_env(np.zeros(n)), a.astype(float), 0.0), n)
            assert np.abs(want).max() > 0.3  # the actuators moved the body
        err[substeps] = np.abs(env.dtheta - want).max()
    assert err[64] < 1.5e-4 and err[8] < 1.5e-3 and err[1] < 0.06
    assert err[1] > 20 * err[8] > 5 * err[64]


def test_start_shapes_are_clipped_to_nine_tenths_of_the_termination_bound(named_scene,
                                                                           task_of):
    """δθ₀ = Σ zᵢ shapeᵢ, scaled down to max|δθ₀| = 0.9 max_deviation where larger, so
    no episode starts terminated; smaller starts are left as they are."""
    task = task_of(named_scene("default", init_amplitude=0.2))
    j = task.flow_offset
    z = np.zeros((3, j + 4))
    z[0, 1:j] = [0.1, -0.2, 0.05]  # small: unchanged
    z[1, 1:j] = [5.0, 3.0, -2.0]   # far beyond the limit: clipped
    z[2, 1:j] = [-4.0, 0.0, 1.0]
    x, xi, rest = task.initial_from_normals(z)
    want = z[:, 1:j] @ task.init_shapes
    limit = 0.9 * task.scene.max_deviation
    assert np.abs(want[1:]).max(axis=1).min() > limit
    np.testing.assert_allclose(x[0], want[0], rtol=1e-15)
    for i in (1, 2):
        assert np.abs(x[i]).max() == pytest.approx(limit, rel=1e-12)
        np.testing.assert_allclose(x[i] / np.abs(x[i]).max(),
                                   want[i] / np.abs(want[i]).max(), rtol=1e-12)
    assert rest.shape == (3, 4)


def test_linear_step_model_reproduces_the_env_step():
    """TaskDynamics.linear_step (the model LQR and MPC design on) against the linear
    env's own step from a perturbed state with an action and no flow:
    δθ₊ = E δθ + B a, the actuation cost c_M0 + 2 g·a + a·(H a), θ₊(1) − θ* =
    head0 + δθ₊(1), and the sensors C δθ₊."""
    from eelenv.envs.garden_eel import GardenEelEnv

    env = GardenEelEnv(flow_amplitude=0.0, init_amplitude=0.0)
    task = env.task
    m = task.linear_step()
    n, k = task.n, task.k
    assert m.E.shape == (n, n) and m.B.shape == (n, k) and m.H.shape == (k, k)
    x0 = 0.05 * np.sin(0.5 * np.pi * spectral.nodes(n)[1:])
    a = np.array([0.3, -0.2, 0.1, 0.4], np.float32)
    env.reset(seed=0, options={"dtheta": x0, "flow": 0.0})
    obs, _, _, _, info = env.step(a)
    a = a.astype(float)
    x1 = m.E @ x0 + m.B @ a
    np.testing.assert_allclose(env.dtheta, x1, rtol=0, atol=1e-12)
    assert info["cost_actuation"] == pytest.approx(task.cost_moment0 + 2 * m.g @ a
                                                   + a @ m.H @ a, rel=1e-9)
    assert info["head_angle"] - task.scene.target_angle == pytest.approx(
        task.head0 + x1[-1], abs=1e-12)
    np.testing.assert_allclose(obs[:m.C.shape[0]], m.C @ x1, rtol=1e-5, atol=1e-6)
