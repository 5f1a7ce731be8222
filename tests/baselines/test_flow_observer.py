"""The Kalman filter of GardenEelSparse-v1 (noisy sensors, the current measured late):
its covariance is what its errors are, it uses what it is told, and the rung's
controllers stand on it."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest

import eelenv  # noqa: F401
from eelenv.tasks import scene_of

pytest.importorskip("casadi")

from eelenv.baselines.controllers import LQR  # noqa: E402
from eelenv.baselines.errors import NotApplicable  # noqa: E402
from eelenv.baselines.expert import Expert  # noqa: E402
from eelenv.baselines.model import linear_model  # noqa: E402
from eelenv.baselines.observers import FlowObserver, Observer, observer_for  # noqa: E402
from eelenv.dynamics.task import build_task  # noqa: E402

N = 64


def _estimate_errors(scene, steps=300):
    """(ξ̂ − ξ, x̂(1) − δθ(1)) of LQR's filter on N copies of ``scene`` after a
    burn-in of 50 steps, over the copies still held, and the controller."""
    env = gym.make_vec("GardenEel-v1", num_envs=N, vectorization_mode="vector_entry_point",
                       scene=scene)
    ctl = LQR(env, shape_weight=3e3)
    n, k = env.unwrapped.task.n, env.unwrapped.task.k
    obs, _ = env.reset(seed=2_000_000)
    state, start = None, np.ones(N, bool)
    exi, ex, alive = [], [], np.ones(N, bool)
    for t in range(steps):
        a, state = ctl.predict(obs, state, start)
        if t >= 50:
            exi.append((state[:, n + k] - env.unwrapped.flow_deviation)[alive])
            ex.append((state[:, n - 1] - env.unwrapped.dtheta[:, n - 1])[alive])
        obs, _, term, trunc, _ = env.step(a)
        alive &= ~(term | trunc)
        start = term | trunc
    return np.concatenate(exi), np.concatenate(ex), ctl


def test_the_filters_covariance_is_the_spread_of_its_errors():
    """Along LQR episodes of Sparse-v1 the measured RMS errors of the flow estimate
    and of the head angle's are the filter's predicted standard deviations (within
    10 %). The coming step's flow ξ = ρξ₋ + k z cannot be known better than its
    fresh kick k (nothing has felt it yet): the filter is within 2 % of that bound,
    because it knows the last step's ξ₋ better than that step's noisy measurement
    alone (σ = flow_noise·A), from the body's response to it."""
    sc = scene_of("sparse-v1")
    exi, ex, ctl = _estimate_errors(sc)
    obs_f = ctl.observer
    assert isinstance(obs_f, FlowObserver)
    n = ctl.model.n
    P = obs_f.covariances[-1]
    assert np.sqrt(np.mean(exi**2)) == pytest.approx(np.sqrt(P[n, n]), rel=0.1)
    assert np.sqrt(np.mean(ex**2)) == pytest.approx(np.sqrt(P[n - 1, n - 1]), rel=0.1)
    task = build_task(sc)
    assert task.ou_kick <= np.sqrt(P[n, n]) < 1.02 * task.ou_kick
    assert np.sqrt(P[n + 1, n + 1]) < 0.8 * sc.flow_noise * sc.flow_amplitude


def test_the_filter_is_the_one_the_sensing_calls_for():
    """Exact next-step flow: the shape-only Observer (Sparse-v0's references keep their
    numbers); the lagged or noisy flow: the FlowObserver; the sensor noise enters
    the measurement covariance (a noisier sensor gets a smaller gain)."""
    v0 = linear_model(build_task(scene_of("sparse")))
    assert type(observer_for(v0)) is Observer
    for changes in ({"flow_sensing": "last"}, {"flow_noise": 0.1}):
        m = linear_model(build_task(scene_of("sparse").replace(**changes)))
        assert type(observer_for(m)) is FlowObserver
    quiet = observer_for(linear_model(build_task(scene_of("sparse-v1").replace(
        sensor_noise=0.005))))
    loud = observer_for(linear_model(build_task(scene_of("sparse-v1"))))
    assert np.abs(loud.gains[-1][:, :2]).max() < np.abs(quiet.gains[-1][:, :2]).max()
    noisy_v0 = observer_for(linear_model(build_task(scene_of("sparse").replace(
        sensor_noise=0.02))))
    assert type(noisy_v0) is Observer
    exact_v0 = observer_for(v0)
    assert np.abs(noisy_v0.gains[-1]).max() < np.abs(exact_v0.gains[-1]).max()


def test_the_estimators_that_read_the_flow_refuse_sparse_v1():
    with pytest.raises(NotApplicable, match="flow_sensing"):
        Expert(build_task(scene_of("sparse-v1")), shape_weight=100.0, estimator="privileged")
    nonlinear = build_task(scene_of("sparse-v1").replace(dynamics="nonlinear"))
    with pytest.raises(NotApplicable, match="flow_sensing"):
        Expert(nonlinear, shape_weight=100.0)  # its EKF


def test_sparse_v1_references_stand_on_the_filter_and_its_ceiling_is_sparse_v0s():
    """The shipped references: the expert holds every held-out episode; the
    ceiling, which knows the current and the state, does not depend on the sensing:
    Sparse-v1's equals Sparse-v0's episode by episode (two computations)."""
    from eelenv.baselines.ceiling import DATA_DIR
    from eelenv.baselines.references import shipped_path

    refs = json.loads(shipped_path("sparse-v1").read_text())["body"]
    assert refs["rung"] == "GardenEelSparse-v1"
    assert len(refs["expert"]["failed"]) == 32 and not any(refs["expert"]["failed"])
    a = json.loads((DATA_DIR / "ceiling_sparse-v1.json").read_text())["ceilings"]
    b = json.loads((DATA_DIR / "ceiling_sparse.json").read_text())["ceilings"]
    assert [c["seed"] for c in a] == [c["seed"] for c in b]
    np.testing.assert_allclose([c["return"] for c in a], [c["return"] for c in b],
                               rtol=1e-9)
