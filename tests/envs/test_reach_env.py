"""The reach rung in both envs: the head target, its observation, the distance cost.

Known answers: the head position r(1) = ∫(cos θ, sin θ) of a straight upright body
is (0, 1) and of the base its own quadrature; the targets are uniform on the disc
(mean radius² = R²/2, the disc's edge the bound); the distance term is w_r|r − r*|²
exactly, recomputed here from the env's shape; the reward is the v1 reward of the
total; a batched copy seeded s is the single env seeded s.
"""

from __future__ import annotations

import numpy as np
import pytest

from eelenv.dynamics.noise import key_from_seed
from eelenv.envs.garden_eel import GardenEelEnv
from eelenv.envs.vector import GardenEelVectorEnv
from eelenv.posture import spectral


@pytest.fixture(scope="module")
def reach(named_scene):
    return named_scene("reach")


@pytest.fixture(scope="module")
def reach_task(reach, task_of):
    return task_of(reach)


def test_default_scene_has_no_target_and_unchanged_observation(task_of, named_scene):
    t = task_of(named_scene("default"))
    assert t.reach_center is None and t.obs_dim == t.readout_dim == 17
    assert t.outcome.reach_weight == 0.0
    env = GardenEelEnv()
    obs, _ = env.reset(seed=0)
    assert obs.shape == (17,) and env.target is None
    _, _, _, _, info = env.step(np.zeros(4, np.float32))
    assert "cost_reach" not in info


def test_head_position_known_answers(reach_task, task_of, named_scene):
    t = reach_task
    n = t.n
    th0 = t.theta0
    # exact in nonlinear mode: the straight upright body has its head at (0, 1)
    up = np.pi / 2 - th0[1:]
    np.testing.assert_allclose(t.head_position(up), [0.0, 1.0], atol=1e-14)
    # the base: its own quadrature, and the region's edge touches it
    np.testing.assert_allclose(t.head_position(np.zeros(n)), t.head_base, atol=1e-15)
    R = t.scene.reach_radius
    assert np.hypot(*(t.head_base - t.reach_center)) == pytest.approx(R, rel=1e-12)
    assert np.hypot(*t.reach_center) + R == pytest.approx(np.hypot(*t.head_base), rel=1e-12)
    # the base head against an independent integration of (cos θ, sin θ) on a fine grid
    s = np.linspace(0, 1, 20001)
    thf = spectral.interpolation_matrix(n, s) @ th0
    from scipy.integrate import trapezoid
    np.testing.assert_allclose(t.head_base, [trapezoid(np.cos(thf), s),
                                             trapezoid(np.sin(thf), s)], atol=1e-6)
    # linear mode: the linearisation, whose error is second order in δθ
    tl = task_of(named_scene("reach", dynamics="linear"))
    x = 1e-3 * np.sin(np.pi * spectral.nodes(n)[1:])
    lin, exact = tl.head_position(x), t.head_position(x)
    assert 0 < np.abs(lin - exact).max() < 1e-6
    assert np.abs(tl.head_position(10 * x) - t.head_position(10 * x)).max() == pytest.approx(
        100 * np.abs(lin - exact).max(), rel=0.05)


def test_targets_are_uniform_on_the_disc_and_per_seed(reach_task):
    t = reach_task
    N = 20000
    T = t.targets(key_from_seed(np.arange(N)), np.zeros(N, np.uint64))
    rad = np.hypot(*(T - t.reach_center).T) / t.scene.reach_radius
    assert rad.max() <= 1.0 and rad.max() > 0.999
    assert np.mean(rad**2) == pytest.approx(0.5, abs=0.01)  # uniform by area: E r² = R²/2
    ang = np.arctan2(*(T - t.reach_center).T[::-1])
    assert abs(np.mean(np.cos(ang))) < 0.02 and abs(np.mean(np.sin(ang))) < 0.02
    # another episode of the same seed draws another target; the same one the same
    T1 = t.targets(key_from_seed(np.arange(3)), np.ones(3, np.uint64))
    assert not np.allclose(T1, T[:3])
    np.testing.assert_array_equal(t.targets(key_from_seed(np.arange(3)),
                                            np.zeros(3, np.uint64)), T[:3])


def test_observation_reward_and_distance_cost(reach):
    env = GardenEelEnv(scene=reach)
    t = env.task
    obs, _ = env.reset(seed=3)
    assert obs.shape == (t.obs_dim,) == (t.readout_dim + 2,)
    r_star = env.target
    np.testing.assert_allclose(obs[-2:], (r_star - t.reach_center) / reach.reach_radius,
                               rtol=1e-6)
    a = np.array([0.2, -0.1, 0.05, 0.0], np.float32)
    obs, r, term, _, info = env.step(a)
    assert not term
    np.testing.assert_allclose(obs[-2:], (r_star - t.reach_center) / reach.reach_radius,
                               rtol=1e-6)
    theta = t.theta0.copy()
    theta[1:] += env.dtheta
    head = np.array([t.weights @ np.cos(theta), t.weights @ np.sin(theta)])
    d2 = float(np.sum((head - r_star) ** 2))
    assert info["distance"] == pytest.approx(np.sqrt(d2), rel=1e-12)
    assert info["cost_reach"] == pytest.approx(reach.reach_weight * d2, rel=1e-12)
    assert info["cost_angle"] == 0.0  # angle_weight 0 on this rung
    assert info["cost"] == pytest.approx(info["cost_actuation"] + info["cost_reach"], rel=1e-14)
    C = reach.reward_clip
    assert r == pytest.approx(1 - min(info["cost"] / t.cost_ref, C) / C, rel=1e-12)
    # a new episode, a new target, in the observation
    obs2, _ = env.reset()
    assert not np.allclose(env.target, r_star)
    np.testing.assert_allclose(obs2[-2:], (env.target - t.reach_center) / reach.reach_radius,
                               rtol=1e-6)


@pytest.mark.parametrize("autoreset", ["NextStep", "SameStep"])
def test_batched_copy_equals_single_env(reach, autoreset):
    """Copy i of the batch seeded s reproduces the single env seeded s + i, through an
    episode end (the batched env resets the copy with its next target)."""
    sc = reach.replace(horizon=6)
    N = 3
    vec = GardenEelVectorEnv(num_envs=N, scene=sc, autoreset_mode=autoreset)
    singles = [GardenEelEnv(scene=sc) for _ in range(N)]
    O, _ = vec.reset(seed=40)
    for i, e in enumerate(singles):
        o, _ = e.reset(seed=40 + i)
        np.testing.assert_allclose(O[i], o, rtol=0, atol=1e-12)
    np.testing.assert_allclose(vec.target, [e.target for e in singles], rtol=0, atol=0)
    rng = np.random.default_rng(1)
    for step in range(6):
        A = (0.1 * rng.standard_normal((N, 4))).astype(np.float32)
        O, R, T, Tr, info = vec.step(A)
        for i, e in enumerate(singles):
            o, r, te, tr, inf = e.step(A[i])
            last = O[i] if not (autoreset == "SameStep" and step == 5) else info["final_obs"][i]
            np.testing.assert_allclose(last, o, rtol=0, atol=1e-10)
            assert R[i] == pytest.approx(r, abs=1e-12)
            assert info["cost_reach"][i] == pytest.approx(inf["cost_reach"], rel=1e-10)
            assert (T[i], Tr[i]) == (te, tr)
    assert (T | Tr).all()  # every copy's episode ended at this step (horizon or loss)
    if autoreset == "SameStep":  # reset at once: the next episode's target is observed
        for i, e in enumerate(singles):
            o, _ = e.reset()
            np.testing.assert_allclose(O[i], o, rtol=0, atol=1e-12)
            np.testing.assert_array_equal(vec.target[i], e.target)


def test_state_round_trip_restores_the_targets(reach):
    vec = GardenEelVectorEnv(num_envs=2, scene=reach)
    vec.reset(seed=7)
    want = vec.target
    st = vec.get_state()
    other = GardenEelVectorEnv(num_envs=2, scene=reach)
    other.reset(seed=99)
    assert not np.allclose(other.target, want)
    other.set_state(st)
    np.testing.assert_array_equal(other.target, want)
    a = np.zeros((2, 4), np.float32)
    np.testing.assert_array_equal(vec.step(a)[0], other.step(a)[0])


def test_seeded_determinism(reach):
    def run():
        env = GardenEelEnv(scene=reach)
        out = [env.reset(seed=5)[0]]
        for _ in range(5):
            out.append(env.step(np.full(4, 0.1, np.float32))[0])
        return np.array(out), env.target

    (a, ta), (b, tb) = run(), run()
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(ta, tb)


def test_gymnasium_and_sb3_check_env(reach):
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    check_env(GardenEelEnv(scene=reach), skip_render_check=True)
    sb3_check_env(GardenEelEnv(scene=reach), warn=True)


@pytest.mark.parametrize("field, value", [("reach_radius", -0.1), ("reach_radius", 0.6),
                                          ("reach_radius", float("nan")),
                                          ("reach_weight", -1.0), ("reach_weight", 1e9)])
def test_bad_reach_fields_raise_naming_them(field, value):
    from eelenv.scene import Scene

    with pytest.raises(ValueError, match=field):
        Scene(**{field: value})


def test_a_region_below_the_seabed_or_beyond_the_head_is_refused(named_scene, task_of):
    # the forward base's head is at height 0.225: a disc of radius 0.3 inside it dips
    # below the seabed
    with pytest.raises(ValueError, match="reach_radius"):
        task_of(named_scene("reach", reach_radius=0.3))


def test_rgb_frames_draw_the_target(reach):
    env = GardenEelEnv(scene=reach, render_mode="rgb_array")
    env.reset(seed=2)
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3
    plain = GardenEelEnv(scene=reach.replace(reach_radius=0.0), render_mode="rgb_array")
    plain.reset(seed=2)
    base = plain.render()
    # the red star of the target (tab:red = (214, 39, 40)) is there, and not without one
    red = np.all(np.abs(frame.astype(int) - [214, 39, 40]) < 30, axis=2)
    red0 = np.all(np.abs(base.astype(int) - [214, 39, 40]) < 30, axis=2)
    assert red.sum() > 20 and red0.sum() == 0
    # where the star is (below the legend's star): the target's position in the axes,
    # x ∈ [−1.05, 1.05] across and y ∈ [−0.1, 1.1] up
    h, w = red.shape
    red[: int(0.35 * h)] = False
    ys, xs = np.nonzero(red)
    assert xs.mean() / w == pytest.approx(0.01 + 0.98 * (env.target[0] + 1.05) / 2.1,
                                          abs=0.03)
    assert 1 - ys.mean() / h == pytest.approx(0.01 + 0.98 * (env.target[1] + 0.1) / 1.2,
                                              abs=0.03)


@pytest.mark.slow
def test_nonlinear_accuracy_during_the_expert_transient(reach):
    """The preset's nonlinear step (error control at substep_tol) against the
    independent collocation/Radau reference along the expert's held-out episode with
    the farthest target, by the project's accuracy protocol (bench.stepping.
    episode_accuracy): every step of the large transient (the body moves by ~0.8 rad)
    within 1e-2 rad, one step from the env's state and along the replay of the
    episode from its start (tools/reach_rung.py accuracy measures it)."""
    from eelenv.baselines.expert import Expert
    from eelenv.baselines.scoring import DEFAULT_SEEDS
    from eelenv.bench.stepping import episode_accuracy

    t = GardenEelEnv(scene=reach).task
    keys = key_from_seed(np.array(DEFAULT_SEEDS))
    T = t.targets(keys, np.zeros(len(DEFAULT_SEEDS), np.uint64))
    seed = int(DEFAULT_SEEDS[int(np.argmax(np.hypot(*(T - t.head_base).T)))])
    got = episode_accuracy(reach, Expert(t, shape_weight=3000.0), seed=seed, steps=40, m=32,
                           trajectory=True)
    assert len(got["errors"]) == 40  # held: every step counted
    assert got["max_dtheta"] > 0.6  # a large motion
    assert got["error"] < 1e-2 and got["trajectory_error"] < 1e-2
