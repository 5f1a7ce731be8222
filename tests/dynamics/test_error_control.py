"""Error-controlled sub-steps: what is refined, what is given up on (visibly), and
that refinement keeps no per-subset buffers."""

from dataclasses import replace

import numpy as np
import pytest

from eelenv.dynamics.nonlinear import nonlinear_propagator
from eelenv.posture import passive, spectral
from eelenv.posture.model import Load

N = 24


@pytest.fixture(scope="module")
def base():
    return passive(300.0).at(spectral.nodes(N)).theta, Load(drag=300.0)


def _kick(P, steps=3, amp=-0.8):
    x = amp * np.sin(0.5 * np.pi * spectral.nodes(N)[1:])[None]
    for _ in range(steps):
        x = P.step(x, np.zeros((1, N + 1)), np.array([0.0]))
    return x


def test_a_tolerance_out_of_reach_is_counted_and_warned_once(base):
    theta0, load = base
    P = replace(nonlinear_propagator(theta0, load, 0.005, 1, tol=1e-9), max_level=1)
    with pytest.warns(RuntimeWarning, match="exceed tol=1e-09"):
        _kick(P)
    assert P.unresolved >= 1 and P.refinements >= 1
    with np.testing.assert_no_warnings():  # once per propagator
        _kick(P, steps=1)


def test_a_reachable_tolerance_leaves_nothing_unresolved(base):
    theta0, load = base
    P = nonlinear_propagator(theta0, load, 0.005, 1, tol=5e-3)
    with np.testing.assert_no_warnings():
        _kick(P, steps=10)
    assert P.refinements > 0 and P.unresolved == 0


def test_refinement_keeps_buffers_only_for_the_stepped_batch_size(base):
    """The NumPy path's workspace (the kernel keeps none)."""
    theta0, load = base
    P = nonlinear_propagator(theta0, load, 0.005, 1, tol=5e-3, backend="numpy")
    s = spectral.nodes(N)[1:]
    rng = np.random.default_rng(0)
    for _ in range(20):  # each step refines a different number of columns
        amps = rng.uniform(-0.9, 0.9, 16)
        x = amps[:, None] * np.sin(0.5 * np.pi * s)[None]
        P.step(x, np.zeros((16, N + 1)), np.zeros(16))
    assert P.refinements > 0
    assert sorted(P._buffers) == [16]


@pytest.mark.slow  # ~9 s: a Radau reference step per state
def test_error_control_bounds_the_error_of_the_env_benchmark_s_violent_switch_steps():
    """The env benchmark's workload on Switch (small random actions: the reclining start
    falls to the seabed): from its states, one step at the preset's tolerance is within
    1e-2 rad of the collocation/Radau reference and closer than the 2 sub-steps the
    stability rule picks, which it re-steps (measured 8.9e-4 against 2.7e-3)."""
    pytest.importorskip("gymnasium")
    from eelenv.bench.stepping_switch import random_action_tradeoff

    rep = random_action_tradeoff("switch", states=8, rounds=1, steps_per_round=20,
                                 settings=((2, None), (None, 5e-3)))
    fixed, ctl = rep["rows"]
    assert rep["max_dtheta"] > 0.4  # beyond the linear range within the first steps
    assert ctl["substeps"] == fixed["substeps"] == 2
    assert ctl["error"] <= 1e-2 and ctl["error"] < 0.5 * fixed["error"]
    assert fixed["refinements_per_step"] == 0 and ctl["refinements_per_step"] > 0


@pytest.mark.parametrize("substeps", [1, 2, 100, 157, 2000, 5001, 10_000])
def test_error_control_never_takes_more_than_the_explicit_sub_step_cap(base, substeps):
    """Refinement stops at MAX_SUBSTEPS sub-steps a step, the bound an explicit
    ``substeps`` has (one step once took over a minute: 26.7 M sub-steps); the
    default counts keep all six levels (2·2⁶ = 128)."""
    from eelenv.dynamics.nonlinear import MAX_LEVEL
    from eelenv.scene import MAX_SUBSTEPS

    theta0, load = base
    P = nonlinear_propagator(theta0, load, 0.005, substeps, tol=1e-12)
    assert substeps * 2**P.max_level <= MAX_SUBSTEPS
    assert P.max_level == MAX_LEVEL or substeps * 2 ** (P.max_level + 1) > MAX_SUBSTEPS


def test_a_capped_step_counts_and_warns_what_it_could_not_resolve(base):
    theta0, load = base
    P = nonlinear_propagator(theta0, load, 0.005, 6000, tol=1e-15)
    assert P.max_level == 0
    with pytest.warns(RuntimeWarning, match="6000 sub-steps still exceed"):
        _kick(P, steps=1)
    assert P.unresolved >= 1


def test_an_automatic_count_above_the_cap_names_dt_and_substeps():
    from eelenv.envs.garden_eel import GardenEelEnv

    with pytest.raises(ValueError, match=r"automatic sub-step count 416667.*dt=1\.0.*substeps"):
        GardenEelEnv(base="passive", drag=1e5, dynamics="nonlinear", dt=1.0,
                     flow_amplitude=0.5, substep_tol=1e-12)


@pytest.mark.parametrize("tol", [5e-3, None])
def test_the_single_envs_column_advance_is_the_batch_step(base, tol):
    """The bound one-column step (what the single env calls) gives each column of a
    batched advance bit for bit (a column's result does not depend on its batch) and
    counts the same refinements and sub-steps per column, with error control in the
    compiled kernel and without it."""
    pytest.importorskip("numba")
    theta0, load = base
    make = lambda: nonlinear_propagator(theta0, load, 0.005, 1, tol=tol, backend="numba")  # noqa: E731
    P, Q = make(), make()
    one = Q.column_advance()
    assert (one == Q.advance) == (tol is None)  # the batch path only without the kernel control
    s = spectral.nodes(N)[1:]
    for amp in np.linspace(-0.9, 0.9, 13):  # small to refined-twice swings
        x = amp * np.sin(0.5 * np.pi * s)[:, None]
        QdM = 0.05 * amp * np.ones((N + 1, 1))
        d = np.array([0.3 * amp])
        a, b = np.empty((N, 2)), np.empty((N, 1))
        P.advance(np.hstack([x, x]), np.hstack([QdM, QdM]), np.r_[d, d], a)
        one(x, QdM, d, b)
        np.testing.assert_array_equal(a[:, :1], b)
        np.testing.assert_array_equal(a[:, 1:], b)
    assert (P.refinements, P.accepted_substeps) == (2 * Q.refinements, 2 * Q.accepted_substeps)
    assert tol is None or Q.refinements > 0


@pytest.mark.parametrize("path", ["propagator", "single env", "gym.make env", "batched env"])
def test_the_unresolved_warning_points_at_the_callers_line(path):
    """Raised at another depth on each path (the single env's fused step, through
    gym.make's wrappers, the batch's step, the propagator itself), the warning names the
    line of this file that called into eelenv, not a frame of eelenv's or Gymnasium's."""
    import warnings

    from eelenv.envs.garden_eel import GardenEelEnv
    from eelenv.envs.vector import GardenEelVectorEnv

    kw = {"dynamics": "nonlinear", "substep_tol": 1e-12}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        if path == "propagator":
            theta0, load = passive(300.0).at(spectral.nodes(N)).theta, Load(drag=300.0)
            P = replace(nonlinear_propagator(theta0, load, 0.005, 1, tol=1e-12), max_level=0)
            P.step(-0.8 * np.sin(0.5 * np.pi * spectral.nodes(N)[1:])[None],
                   np.zeros((1, N + 1)), np.array([0.0]))
        elif path in ("single env", "gym.make env"):
            if path == "single env":
                env = GardenEelEnv(**kw)
            else:
                import gymnasium as gym

                env = gym.make("GardenEel-v1", **kw)
            env.reset(seed=0)
            env.step(np.ones(env.action_space.shape, dtype=np.float32))
        else:
            venv = GardenEelVectorEnv(num_envs=3, **kw)
            venv.reset(seed=0)
            venv.step(np.ones((3, *venv.single_action_space.shape)))
    ours = [w for w in caught if "still exceed" in str(w.message)]
    assert len(ours) == 1 and ours[0].filename == __file__
