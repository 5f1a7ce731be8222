"""The Switch rung's env behaviour: admissibility termination (issue 13, rung 6)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from eelenv.envs.garden_eel import GardenEelEnv
from eelenv.envs.vector import GardenEelVectorEnv
from eelenv.scene import Scene


@pytest.fixture(scope="module")
def switch(named_scene):
    return named_scene("switch")


@pytest.fixture(scope="module")
def task(switch, task_of):
    return task_of(switch)


def _dtheta(task, theta):
    """δθ on σ_1 … σ_n of a shape θ(σ) given as a function."""
    return theta(task.sigma[1:]) - task.theta0[1:]


def test_termination_field_is_validated_and_defaults_to_deviation():
    assert Scene().termination == "deviation"
    with pytest.raises(ValueError, match="termination"):
        Scene(termination="distance")


@pytest.mark.parametrize("c", [0.5, 2.0, 3.0, 3.3, 4.0, 5.0])
def test_seabed_measure_is_the_analytic_lowest_point(task, c):
    """θ = π/2 + cσ: y(σ) = ∫₀^σ cos(cσ') dσ' = sin(cσ)/c, so the measure is
    −min_i sin(cσᵢ)/c over the nodes σᵢ > 0: below the seabed iff c > π (the curve's
    turning reaches π before the tip). A single arc (turning < 2π) never crosses."""
    s = task.sigma[1:]
    m = task.inadmissibility(_dtheta(task, lambda x: math.pi / 2 + c * x)[None])[0]
    expected = -np.min(np.sin(c * s) / c)
    assert m == pytest.approx(expected, abs=1e-12)
    assert (m > 0) == (c > math.pi)


def test_crossing_test_agrees_with_a_brute_force_segment_check(task):
    """Random wiggly shapes: the pruned vectorised crossing test equals the plain
    O(n²) check of every non-adjacent segment pair of the node polyline."""
    n = task.n
    Qs, q0 = task.admissibility.position_rows
    rng = np.random.default_rng(3)
    s = task.sigma[1:]
    th = np.array([math.pi / 2 + sum(rng.normal() * rng.uniform(0.5, 6) * np.sin((m + 0.5)
                                                                                  * math.pi * s)
                                     for m in range(6)) for _ in range(300)])

    def brute(t):
        p = np.zeros((n + 1, 2))
        p[1:, 0], p[1:, 1] = Qs @ np.cos(t), Qs @ np.sin(t) + q0

        def cr(u, w):
            return u[0] * w[1] - u[1] * w[0]

        for i in range(n):
            for j in range(i + 2, n):
                a, b, c, d = p[i], p[i + 1], p[j], p[j + 1]
                if cr(b - a, c - a) * cr(b - a, d - a) < 0 and \
                        cr(d - c, a - c) * cr(d - c, b - c) < 0:
                    return True
        return False

    expected = np.array([brute(t) for t in th])
    got = task.admissibility.crosses(th, np.sin(th) @ Qs.T + q0)
    assert 50 < expected.sum() < 300  # both kinds present
    np.testing.assert_array_equal(got, expected)


def test_a_loop_above_the_seabed_is_inadmissible(task):
    """Up, a full turn of a small circle, up again: y > 0 everywhere, but it crosses."""
    def loop(s):
        return math.pi / 2 + 2.2 * math.pi * np.clip((s - 0.3) / 0.4, 0.0, 1.0)

    th = loop(task.sigma[1:])
    Qs, q0 = task.admissibility.position_rows
    assert (np.sin(th) @ Qs.T + q0).min() > 0
    assert task.inadmissibility(_dtheta(task, loop)[None])[0] == 1.0
    # the optimal postures of both branches are admissible
    assert task.inadmissibility(np.zeros((1, task.n)))[0] < 0
    assert np.isnan(task.inadmissibility(np.full((1, task.n), np.nan))[0])


def test_inadmissible_start_terminates_and_a_far_admissible_one_does_not(switch, task):
    """Admissible termination fires on a constructed shape below the seabed (reward 0)
    and not on an admissible one 1.5 rad from the base, which the default
    termination ("deviation", max_deviation 1) would end."""
    below = _dtheta(task, lambda s: math.pi / 2 - 6.0 * s)  # y = sin(6σ)/6 < 0 beyond 0.52
    far = _dtheta(task, lambda s: math.pi / 2 + 1.2 * s)  # leaning upstream, high
    assert np.abs(far).max() > 1.2
    for scene, lost_far in ((switch, False), (switch.replace(termination="deviation"), True)):
        env = GardenEelEnv(scene=scene)
        env.reset(seed=0, options={"dtheta": below, "flow": 0.0})
        _, r, term, trunc, _ = env.step(np.zeros(task.k, np.float32))
        assert term and not trunc and r == 0.0
        env.reset(seed=0, options={"dtheta": far, "flow": 0.0})
        _, r, term, _, info = env.step(np.zeros(task.k, np.float32))
        assert term == lost_far and info["deviation"] > scene.max_deviation
        assert (r > 0) == (not lost_far)


def test_batched_copy_equals_the_single_env_and_is_deterministic(switch):
    """Copy i of a batch seeded s is the single env seeded s + i: observations,
    rewards and terminations, with episodes that end (random actions ground the
    body) and the error control of the nonlinear steps active."""
    steps, N = 60, 3
    rng = np.random.default_rng(0)
    acts = rng.uniform(-0.3, 0.3, (steps, N, switch.actuators)).astype(np.float32)
    venv = GardenEelVectorEnv(num_envs=N, scene=switch)
    obs, _ = venv.reset(seed=40)
    O, R, T = [obs], [], []
    for a in acts:
        obs, r, term, trunc, _ = venv.step(a)
        O.append(obs)
        R.append(r)
        T.append(term)
    O, R, T = np.array(O), np.array(R), np.array(T)
    assert T.sum() >= 2
    for _rep in range(2):  # twice: seeded determinism
        env = GardenEelEnv(scene=switch)
        obs, _ = env.reset(seed=41)
        so, sr, st = [obs], [], []
        done = False
        for i in range(steps):
            if done:  # the batch's NEXT_STEP autoreset
                obs, _ = env.reset()
                so.append(obs)
                sr.append(0.0)
                st.append(False)
                done = False
                continue
            obs, r, term, trunc, _ = env.step(acts[i, 1])
            so.append(obs)
            sr.append(r)
            st.append(term)
            done = term or trunc
        np.testing.assert_allclose(np.array(so), O[:, 1], rtol=0, atol=1e-5)
        np.testing.assert_allclose(np.array(sr), R[:, 1], rtol=1e-9, atol=1e-9)
        np.testing.assert_array_equal(np.array(st), T[:, 1])


def test_gymnasium_and_sb3_check_env(switch):
    from gymnasium.utils.env_checker import check_env

    check_env(GardenEelEnv(scene=switch), skip_render_check=True)
    sb3 = pytest.importorskip("stable_baselines3.common.env_checker")
    sb3.check_env(GardenEelEnv(scene=switch), warn=True)


def test_frames_show_the_branch_to_reach_and_the_seabed(switch):
    """rgb_array frames of the Switch preset draw the forward branch (green, dashed)
    and the seabed band; the default scene's frames have neither."""
    pytest.importorskip("matplotlib")

    def count(frame, rgb):
        return int((np.abs(frame.astype(int) - rgb).max(axis=2) <= 8).sum())

    green = (44, 160, 44)
    frames = {}
    for name, scene in (("switch", switch), ("default", Scene())):
        env = GardenEelEnv(scene=scene, render_mode="rgb_array")
        env.reset(seed=0)
        frames[name] = env.render()
        env.close()
    assert frames["switch"].shape == frames["default"].shape == (280, 480, 3)
    assert count(frames["switch"], green) > 300 and count(frames["default"], green) == 0
    sand = (235, 235, 189)  # the seabed band: tab:olive at alpha 0.3 on white
    assert count(frames["switch"], sand) > 2000 and count(frames["default"], sand) == 0
