"""The compiled kernels (numba backend) against the NumPy forms, which define them: the
ETD2RK step's definition is eelenv.dynamics.step_model.etd2rk (the propagator's NumPy
products fold it into two matrices, as the kernel does).

Each kernel does the NumPy form's arithmetic column by column with sums in another
order, so the two agree to rounding, not bit for bit; a kernel that dropped a term,
a sub-step or a crossing would differ by far more than the tolerances here.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import replace

import numpy as np
import pytest

from eelenv.dynamics import nonlinear, step_model
from eelenv.dynamics.task import build_task
from eelenv.tasks import scene_of

pytest.importorskip("numba")


@pytest.fixture(scope="module")
def switch_task():
    return build_task(scene_of("switch"))


def _numpy_task(task):
    """The same task with the NumPy backend (and no cached results)."""
    return replace(task, propagator=replace(task.propagator, backend="numpy"))


def _wiggles(task, count, seed, amp=(0.2, 2.5)):
    """δθ of random wiggly shapes about the base (some cross themselves)."""
    rng = np.random.default_rng(seed)
    s = task.sigma[1:]
    th = np.array([math.pi / 2 + sum(rng.normal() * rng.uniform(*amp)
                                     * np.sin((m + 0.5) * math.pi * s) for m in range(6))
                   for _ in range(count)])
    return th - task.theta0[1:]


def test_auto_takes_numba_when_installed_and_numpy_is_asked_by_name(switch_task):
    P = switch_task.propagator
    assert P.backend == "numba"
    Pn = nonlinear.nonlinear_propagator(P.theta0, P.load, P.dt, P.substeps, backend="numpy")
    assert Pn.backend == "numpy"
    with pytest.raises(ValueError, match="backend"):
        nonlinear.nonlinear_propagator(P.theta0, P.load, P.dt, P.substeps, backend="fast")


@pytest.mark.parametrize("N", [1, 3, nonlinear.KERNEL_COLUMNS])
@pytest.mark.parametrize("level", [0, 2])
def test_etd2rk_kernel_equals_the_matrix_products(switch_task, N, level):
    """Large random states (0.5 rad), a random flow per column and a scalar one; the
    level-2 matrices (4× the sub-steps) too; the corrections as well as the states."""
    P = switch_task.propagator
    Pn = replace(P, backend="numpy")
    rng = np.random.default_rng(N + 10 * level)
    n = P.n
    x = 0.5 * rng.standard_normal((n, N))
    QdM = 0.2 * rng.standard_normal((n + 1, N))
    for d in (0.3 * rng.standard_normal(N), np.array([0.25])):
        a, b = np.empty((n, N)), np.empty((n, N))
        ea = P._advance_level(x, QdM, d, a, level)
        eb = Pn._advance_level(x, QdM, d, b, level)
        assert np.abs(a - x).max() > 1e-2  # the step moved the state
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
        np.testing.assert_allclose(ea, eb, rtol=1e-9, atol=1e-15)
        if level == 0:  # the shared form itself
            dd = np.broadcast_to(d, (N,))[:, None]
            want = step_model.etd2rk(x.T, QdM.T, dd, step_model.step_parts(P))
            np.testing.assert_allclose(a, want.T, rtol=0, atol=1e-12)


def test_error_control_refines_the_same_columns_with_either_backend(switch_task):
    """A violent kick (up to 2 rad) with a different flow and moment per column needs
    refinement: the same total re-steps and the same states after five steps (a
    column accepted at another level would differ by ~1e-3, not 1e-10)."""
    P = replace(switch_task.propagator)  # fresh counters
    Pn = replace(P, backend="numpy")
    n, N = P.n, 4
    rng = np.random.default_rng(3)
    x0 = 2.0 * rng.uniform(-1, 1, (n, N)) * np.sin(0.5 * math.pi * switch_task.sigma[1:])[:, None]
    QdM = 0.3 * rng.standard_normal((n + 1, N))
    d = 0.4 * rng.uniform(-1, 1, N)
    xa, xb = x0.copy(), x0.copy()
    for _ in range(5):
        ya, yb = np.empty_like(xa), np.empty_like(xb)
        P.advance(xa, QdM, d, ya)
        Pn.advance(xb, QdM, d, yb)
        xa, xb = ya, yb
    assert P.refinements > 0 and P.refinements == Pn.refinements
    assert P.accepted_substeps == Pn.accepted_substeps > 5 * N * P.substeps
    np.testing.assert_allclose(xa, xb, rtol=0, atol=1e-10)
    # one column at a time (a single env's path) gives the same columns
    P1 = replace(P)
    for c in range(N):
        xc = x0[:, c:c + 1].copy()
        for _ in range(5):
            yc = np.empty_like(xc)
            P1.advance(xc, QdM[:, c:c + 1], d[c:c + 1], yc)
            xc = yc
        np.testing.assert_allclose(xc[:, 0], xb[:, c], rtol=0, atol=1e-10)
    assert P1.refinements == Pn.refinements
    assert P1.accepted_substeps == Pn.accepted_substeps


def test_buoyancy_enters_the_kernel_as_in_numpy(switch_task):
    """The ladder's scenes have no buoyancy; the remainder's cos θ term is checked on a
    propagator with Λ_B = ±50 about the same base (any θ₀ will do for the comparison)."""
    P0 = switch_task.propagator
    rng = np.random.default_rng(4)
    n, N = P0.n, 3
    x = 0.5 * rng.standard_normal((n, N))
    QdM = 0.2 * rng.standard_normal((n + 1, N))
    d = 0.2 * rng.standard_normal(N)
    for buoyancy in (50.0, -50.0):
        load = type(P0.load)(drag=P0.load.drag, buoyancy=buoyancy)
        P = nonlinear.nonlinear_propagator(P0.theta0, load, P0.dt, P0.substeps, tol=P0.tol)
        Pn = replace(P, backend="numpy")
        assert P._cos[1] != 0.0
        a, b = np.empty((n, N)), np.empty((n, N))
        P.advance(x, QdM, d, a)
        Pn.advance(x, QdM, d, b)
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)


def test_a_scalar_flow_and_wrong_shapes(switch_task):
    """advance takes d as a 0-d or (1,) array in both backends; shapes that do not
    agree are a ValueError from the kernel, never a read past an array."""
    P = replace(switch_task.propagator)
    Pn = replace(P, backend="numpy")
    n = P.n
    x = 0.1 * np.ones((n, 1))
    QdM = np.zeros((n + 1, 1))
    for d in (np.float64(0.2), np.array(0.2), np.array([0.2])):
        a, b = np.empty((n, 1)), np.empty((n, 1))
        P.advance(x, QdM, d, a)
        Pn.advance(x, QdM, np.atleast_1d(d), b)
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-13)
    with pytest.raises(ValueError, match="shapes"):
        P.advance(x, QdM, np.zeros(1), np.empty((n, 2)))
    with pytest.raises(ValueError, match="d must"):
        P.advance(np.zeros((n, 2)), np.zeros((n + 1, 2)), np.zeros(3), np.empty((n, 2)))
    with pytest.raises(ValueError, match="shapes"):
        switch_task.shape_measures(np.zeros(n - 1), 0.0)


@pytest.mark.parametrize("N", [1, 2])
def test_a_nan_column_stays_nan_and_is_refined_as_in_numpy(switch_task, N):
    for backend in ("numba", "numpy"):
        P = replace(switch_task.propagator, backend=backend)
        n = P.n
        x = np.zeros((n, N))
        x[3, N - 1] = np.nan
        out = np.empty((n, N))
        with pytest.warns(RuntimeWarning, match="still exceed"):
            P.advance(x, np.zeros((n + 1, N)), np.zeros(N), out)
        assert np.isnan(out[:, N - 1]).all() and np.isfinite(out[:, :N - 1]).all()
        assert P.unresolved == 1 and P.refinements == P.max_level


@pytest.mark.parametrize("N", [1, 3])
def test_no_refinement_allowed_counts_the_columns_over_the_tolerance(switch_task, N):
    """max_level 0: a column over the tolerance is accepted, counted and warned, with
    either backend (also one column: the single env's path)."""
    got = []
    for backend in ("numba", "numpy"):
        P = replace(switch_task.propagator, max_level=0, backend=backend)
        n = P.n
        x = 2.0 * np.ones((n, N))
        out = np.empty((n, N))
        with pytest.warns(RuntimeWarning, match="still exceed"):
            P.advance(x, np.zeros((n + 1, N)), np.zeros(N), out)
        got.append((P.unresolved, P.refinements, out))
    assert got[0][0] == got[1][0] == N and got[0][1] == got[1][1] == 0
    np.testing.assert_allclose(got[0][2], got[1][2], rtol=0, atol=1e-12)


def test_a_pickled_env_steps_in_a_fresh_process(tmp_path):
    """A pickled nonlinear env (as SubprocVecEnv ships it) steps in a new interpreter
    that has not loaded the kernels, and gives the parent's step."""
    import pickle
    import subprocess
    import sys

    from eelenv.envs.garden_eel import GardenEelEnv

    env = GardenEelEnv(scene=scene_of("switch"))
    env.reset(seed=3)
    a = np.full(env.action_space.shape, 0.1, np.float32)
    path = tmp_path / "env.pkl"
    path.write_bytes(pickle.dumps(env))
    want, *_ = env.step(a)
    code = ("import pickle, sys, numpy as np\n"
            f"env = pickle.loads(open({str(path)!r}, 'rb').read())\n"
            f"obs, *_ = env.step(np.full({env.action_space.shape}, 0.1, np.float32))\n"
            "print(env.task.propagator.backend); np.save(sys.argv[1], obs)")
    out = tmp_path / "obs.npy"
    run = subprocess.run([sys.executable, "-c", code, str(out)], capture_output=True,
                         text=True, check=False)
    assert run.returncode == 0, run.stderr[-2000:]
    assert run.stdout.split()[-1] == "numba"
    np.testing.assert_array_equal(np.load(out), want)


def test_inadmissibility_kernel_equals_the_numpy_test_row_by_row(switch_task):
    """Wiggly shapes (most cross themselves, tests/dynamics/test_admissibility.py),
    shapes below the seabed and non-finite ones: the same crossings and measure."""
    t = switch_task
    tn = _numpy_task(t)
    X = _wiggles(t, 120, seed=7)
    X[:5] = 0.0  # the base itself (admissible)
    X[5] = math.pi / 2 + 2.0 - t.theta0[1:]  # θ = π/2 + 2 throughout: into the seabed
    X[6, 4], X[7, 10] = np.nan, np.inf
    ref = tn.inadmissibility(X)  # the batch: NumPy
    got = np.array([t.inadmissibility(X[i:i + 1])[0] for i in range(len(X))])
    crossing = ref >= 1.0
    assert 20 < crossing.sum() < 110 and (ref[:5] <= 0).all() and ref[5] > 0
    assert np.isnan(ref[6]) and np.isnan(ref[7])
    np.testing.assert_array_equal(np.isnan(got), np.isnan(ref))
    np.testing.assert_array_equal(got >= 1.0, crossing)
    ok = np.isfinite(ref)
    np.testing.assert_allclose(got[ok], ref[ok], rtol=1e-12, atol=1e-14)
    # a few rows at once take the kernel too
    np.testing.assert_allclose(t.inadmissibility(X[8:8 + nonlinear.KERNEL_COLUMNS]),
                               ref[8:8 + nonlinear.KERNEL_COLUMNS], rtol=1e-12, atol=1e-14)


def test_narrow_base_skips_no_crossing_the_kernel_must_find():
    """On a base whose angle range is under π (the stable hold's, made nonlinear and
    admissible), the range filter decides which rows are tested in both forms."""
    t = build_task(scene_of("forward").replace(dynamics="nonlinear", termination="admissible"))
    assert not t.admissibility.base_is_wide and t.propagator.backend == "numba"
    tn = _numpy_task(t)
    X = _wiggles(t, 80, seed=11, amp=(0.1, 3.0))
    ref = tn.inadmissibility(X)
    got = np.array([t.inadmissibility(X[i:i + 1])[0] for i in range(len(X))])
    assert (ref >= 1.0).sum() > 5 and (ref < 1.0).sum() > 5
    np.testing.assert_array_equal(got >= 1.0, ref >= 1.0)
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("scene", ["switch", "reach", "gusts"])
def test_shape_measures_equal_the_three_numpy_methods(scene):
    t = build_task(scene_of(scene))
    tn = _numpy_task(t)
    for x in _wiggles(t, 6, seed=2, amp=(0.05, 1.0)):
        drag, head, m = t.shape_measures(x, 0.2)
        drag_n, head_n, m_n = tn.shape_measures(x, 0.2)
        assert drag == pytest.approx(float(tn.drag_force(x, 0.2)), rel=1e-13)
        assert drag_n == pytest.approx(float(tn.drag_force(x, 0.2)), rel=0)
        np.testing.assert_allclose(head, tn.head_position(x), rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(head_n, tn.head_position(x), rtol=0)
        if t.scene.termination == "admissible":
            assert m == pytest.approx(float(tn.inadmissibility(x[None])[0]), rel=1e-12,
                                      abs=1e-14)
        else:
            assert m == 0.0 == m_n


@pytest.mark.parametrize("rung", ["GardenEelSwitch-v0", "GardenEelReach-v0",
                                  "GardenEelGusts-v0"])
def test_an_episode_without_numba_is_the_same_episode(rung, monkeypatch):
    """The env built as if numba were absent (the NumPy forms) runs the same episode
    under the same random actions, to rounding."""
    import gymnasium as gym

    from eelenv.envs import register_envs

    register_envs()

    def episode():
        """40 steps under small random actions, resetting when an episode ends (these
        rungs lose their posture quickly under random actions)."""
        env = gym.make(rung)
        obs, _ = env.reset(seed=5)
        acts = np.random.default_rng(1).uniform(-0.05, 0.05, (40, env.action_space.shape[0]))
        rows = [obs]
        costs = []
        for a in acts:
            obs, r, term, trunc, info = env.step(a.astype(np.float32))
            rows.append(obs)
            costs.append((r, info["cost"], info["drag_force"], term))
            if term or trunc:
                obs, _ = env.reset()
                rows.append(obs)
        return env.unwrapped.task.propagator.backend, np.array(rows), np.array(costs)

    b1, o1, c1 = episode()
    monkeypatch.setattr(nonlinear, "_KERNELS", [None])
    b2, o2, c2 = episode()
    assert (b1, b2) == ("numba", "numpy")
    assert o1.shape == o2.shape and len(o1) > 40
    np.testing.assert_allclose(o1, o2, rtol=0, atol=1e-6)  # float32 observations
    np.testing.assert_allclose(c1, c2, rtol=1e-9, atol=1e-12)


def test_a_column_does_not_depend_on_its_batch_up_to_the_kernel_limit(switch_task):
    """Every batch the benchmark evaluates (32 seeds) takes the kernel, so a column's
    step is bit for bit the same alone and in the batch, refinements included."""
    P = replace(switch_task.propagator)
    n, N = P.n, 32
    assert N <= nonlinear.KERNEL_COLUMNS
    rng = np.random.default_rng(9)
    x = 1.5 * rng.uniform(-1, 1, (n, N)) * np.sin(0.5 * math.pi * switch_task.sigma[1:])[:, None]
    QdM = 0.3 * rng.standard_normal((n + 1, N))
    d = 0.3 * rng.uniform(-1, 1, N)
    batch = np.empty((n, N))
    P.advance(x, QdM, d, batch)
    assert P.refinements > 0
    for c in range(N):
        alone = np.empty((n, 1))
        P.advance(x[:, c:c + 1], QdM[:, c:c + 1], d[c:c + 1], alone)
        np.testing.assert_array_equal(alone[:, 0], batch[:, c])
    rows = _wiggles(switch_task, N, seed=5)
    m = switch_task.inadmissibility(rows)
    np.testing.assert_array_equal(
        m, [switch_task.inadmissibility(rows[i:i + 1])[0] for i in range(N)])


@pytest.mark.parametrize("N", [1, 6, 13])
def test_controlled_kernel_is_the_first_level_within_tol_stepped_in_full(switch_task, N):
    """The controlled kernel stops a level at the first sub-step where its block is all
    over the tolerance and steps four columns together: each column must still be, bit
    for bit, the uncontrolled kernel's step at the first level whose full step is within
    tol (every level below it over tol), stepped alone."""
    P = replace(switch_task.propagator)
    K = nonlinear.compiled_kernels()
    n = P.n
    rng = np.random.default_rng(N)
    amp = np.geomspace(0.01, 2.0, N)[None, :]  # from no refinement to the last level
    x = amp * rng.standard_normal((n, N))
    QdM = 0.2 * amp * rng.standard_normal((n + 1, N))
    d = 0.3 * rng.uniform(-1, 1, N)
    out = np.empty((n, N))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a column over tol at the top
        P.advance(x, QdM, d, out)
    _, c1, c2 = P._cos
    levels = []
    for c in range(N):
        for level in range(P.max_level + 1):
            S1T, S2T, count = P._level_T(level)
            alone, err = np.empty((n, 1)), np.empty(1)
            K.etd2rk(x[:, c:c + 1], QdM[:, c:c + 1], d[c:c + 1], P.theta0, S1T, S2T, count,
                     c1, c2, alone, err)
            if err[0] <= P.tol or level == P.max_level:
                break
        levels.append(level)
        np.testing.assert_array_equal(alone[:, 0], out[:, c])
    assert P.refinements == sum(levels)
    assert P.accepted_substeps == sum(P.substeps * 2**lv for lv in levels)
    if N > 1:
        assert len(set(levels)) > 1  # the batch mixes levels


@pytest.mark.parametrize("scene", ["switch", "reach", "gusts-v1"])
def test_the_fused_column_step_is_the_step_then_the_measures(scene):
    """TaskDynamics.column_step (the single env's one compiled call) gives δθ₊ and the
    shape measures bit for bit as column_advance followed by shape_measures, counting
    the same refinements and sub-steps, over swings from small to ones that are refined
    and shapes that cross themselves (Switch's admissibility)."""
    t, u = build_task(scene_of(scene)), build_task(scene_of(scene))
    fused, advance = t.column_step(), u.propagator.column_advance()
    assert fused is not None
    n, levels = t.n, set()
    X = _wiggles(t, 24, seed=5, amp=(0.02, 1.5))
    rng = np.random.default_rng(6)
    for x in X:
        QdM = rng.normal(0.0, 0.05, (n + 1, 1))
        dv = np.array([rng.uniform(-0.3, 0.3)])
        a, b = np.empty((n, 1)), np.empty((n, 1))
        before = u.propagator.refinements
        got = fused(x[:, None].copy(), QdM, dv, a, float(dv[0]))
        advance(x[:, None].copy(), QdM, dv, b)
        levels.add(u.propagator.refinements - before)
        np.testing.assert_array_equal(a, b)
        assert got == u.shape_measures(b[:, 0], float(dv[0]))
    assert (t.propagator.refinements, t.propagator.accepted_substeps) == (
        u.propagator.refinements, u.propagator.accepted_substeps)
    assert len(levels) >= 2  # accepted at the first level and refined
    if t.scene.termination == "admissible":
        assert any(u.shape_measures(x, 0.0)[2] >= 1.0 for x in X)  # a crossing shape


def test_no_fused_step_without_error_control_in_the_kernel():
    """Fixed sub-steps (Gusts-v0) or the NumPy backend: no fused call (the env then
    steps and measures separately)."""
    t = build_task(scene_of("gusts"))
    assert t.propagator.tol is None and t.column_step() is None
    assert _numpy_task(build_task(scene_of("switch"))).column_step() is None


def test_packing_refuses_arguments_that_do_not_agree():
    from eelenv.dynamics import _kernels

    n, L = 5, 3
    m = n + 1
    good = dict(theta0=np.zeros(m), S1Ts=np.zeros((L, 2 * m + 2, 2 * m)),
                S2Ts=np.zeros((L, 3 * m, m)), counts=np.array([3, 6, 12]), tol=0.01,
                c1=0.0, c2=1.0, theta0_inner=np.zeros(n), w_inner=np.ones(n), w0=0.1,
                Qs=np.zeros((n, n)), q0=np.zeros(n), admissible=True, base_wide=False)
    F, ints = _kernels.pack_column_step(**good)
    assert F.size == 4 + m + L * (2 * m + 2) * 2 * m + L * 3 * m * m + 3 * n + n * n
    assert ints.tolist() == [m, L, n, 1, 0, 3, 6, 12]
    for name, bad in [("S1Ts", np.zeros((L, 2 * m + 1, 2 * m))), ("S2Ts", np.zeros((L, m, m))),
                      ("w_inner", np.ones(n - 1)), ("Qs", np.zeros((n, m))),
                      ("theta0", np.zeros(m + 1))]:
        with pytest.raises(ValueError, match="do not agree"):
            _kernels.pack_column_step(**{**good, name: bad})
