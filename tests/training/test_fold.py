"""The observation normalisation folded into a policy's weights: stock SB3 ``Algo.load``
then acts on raw observations exactly as the policy acted on normalised ones."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("sb3_contrib")

import gymnasium as gym  # noqa: E402
import torch  # noqa: E402

from eelenv.envs import register_envs  # noqa: E402
from eelenv.policies import (  # noqa: E402
    ALGOS,
    algo_class,
    default_policy,
    export_policy,
    fold_policy_file,
    input_layers,
    load_policy,
)

SMALL = {"ppo": dict(net_arch=dict(pi=[16], vf=[16])),
         "ppo-linear": dict(net_arch=dict(pi=[], vf=[16])),  # the shipped PPO's actor
         "recurrentppo-linear": dict(net_arch=dict(pi=[], vf=[]), lstm_hidden_size=8),
         "sac-linear": dict(net_arch=[]),
         "sac": dict(net_arch=[16, 16]), "td3": dict(net_arch=[16, 16]),
         "tqc": dict(net_arch=[16, 16], n_quantiles=5, n_critics=2),
         "recurrentppo": dict(net_arch=dict(pi=[16], vf=[16]), lstm_hidden_size=8)}


def _model(variant, env, **extra):
    algo = variant.split("-")[0]
    kw = {"policy_kwargs": {**SMALL[variant], **extra}, "seed": 0, "device": "cpu"}
    if algo in ("sac", "td3", "tqc"):
        kw["buffer_size"] = 100
    return algo_class(algo)(default_policy(algo), env, **kw)


def _stats(d, seed=0):
    rng = np.random.default_rng(seed)
    return SimpleNamespace(mean=rng.normal(0, 1.0, d), var=rng.uniform(0.01, 4.0, d))


VARIANTS = (*ALGOS, "ppo-linear", "recurrentppo-linear", "sac-linear")


@pytest.mark.parametrize("variant", VARIANTS)
def test_stock_load_of_the_folded_file_acts_as_the_normalised_policy(tmp_path, variant):
    register_envs()
    algo = variant.split("-")[0]
    env = gym.make("GardenEel-v1")
    d = env.observation_space.shape[0]
    model = _model(variant, env)
    rms = _stats(d)
    src = export_policy(model, rms, tmp_path / "src.zip", algo)
    dst = fold_policy_file(src, tmp_path / "folded.zip")
    ref = load_policy(src)  # normalises each observation itself
    folded = algo_class(algo).load(dst, device="cpu")  # stock SB3, raw observations
    assert load_policy(dst).mean is None  # nothing left to apply
    # raw observations within VecNormalize's clip (|z| < 10), a batch of 16 over 5 steps
    obs = (rms.mean + np.sqrt(rms.var) * np.random.default_rng(1).uniform(-3, 3, (5, 16, d))
           ).astype(np.float32)
    s_ref = s_fold = None
    start = np.ones(16, bool)
    for t in range(5):
        a_ref, s_ref = ref.predict(obs[t], state=s_ref, episode_start=start,
                                   deterministic=True)
        a_fold, s_fold = folded.predict(obs[t], state=s_fold, episode_start=start,
                                        deterministic=True)
        np.testing.assert_allclose(a_fold, a_ref, rtol=1e-4, atol=1e-5)
        start = np.zeros(16, bool)
    # the statistics do matter: the model on raw observations acts otherwise
    raw = ref.model.predict(obs[-1], state=s_ref, episode_start=np.zeros(16, bool),
                            deterministic=True)[0]
    assert np.abs(raw - a_ref).max() > 0.1 * np.abs(a_ref).max() > 0
    # the critics read the same observation: values / Q-values agree too
    with torch.no_grad():
        z = torch.as_tensor(ref.normalize(obs[0]))
        x = torch.as_tensor(obs[0])
        if algo == "ppo":
            v_ref, v_fold = ref.model.policy.predict_values(z), folded.policy.predict_values(x)
        elif algo == "recurrentppo":  # the critic's LSTM from a zero state
            from sb3_contrib.common.recurrent.type_aliases import RNNStates

            def values(policy, x):
                n, h = policy.lstm_critic.num_layers if policy.lstm_critic else 1, \
                    policy.lstm_actor.hidden_size
                zero = (torch.zeros(n, 16, h), torch.zeros(n, 16, h))
                return policy.predict_values(x, RNNStates(zero, zero).vf, torch.ones(16))

            v_ref, v_fold = values(ref.model.policy, z), values(folded.policy, x)
        else:
            a = torch.zeros((16, env.action_space.shape[0]))
            v_ref, v_fold = ref.model.policy.critic(z, a), folded.policy.critic(x, a)
            if isinstance(v_ref, tuple):  # SAC, TD3: one Q per critic; TQC: quantiles
                v_ref, v_fold = torch.cat(v_ref, dim=1), torch.cat(v_fold, dim=1)
    np.testing.assert_allclose(v_fold.numpy(), v_ref.numpy(), rtol=1e-4, atol=1e-4)


@pytest.mark.parametrize("variant", VARIANTS)
def test_the_input_layers_are_every_layer_reading_the_observation(variant):
    """The folded layers are exactly those whose inputs start with the observation: the
    2-D weights with obs_dim (actor) or obs_dim + act_dim (critic) input columns."""
    register_envs()
    env = gym.make("GardenEel-v1")
    d, k = env.observation_space.shape[0], env.action_space.shape[0]
    model = _model(variant, env)
    found = {id(p) for layer in input_layers(model, variant.split("-")[0])
             for p in ([layer.weight_ih_l0] if isinstance(layer, torch.nn.LSTM)
                       else [layer.weight])}
    wide = {id(p) for p in model.policy.parameters() if p.ndim == 2 and p.shape[1] in (d, d + k)}
    assert found == wide and found


def test_a_policy_without_statistics_is_refused(tmp_path):
    register_envs()
    env = gym.make("GardenEel-v1")
    src = export_policy(_model("ppo", env), None, tmp_path / "raw.zip", "ppo")
    with pytest.raises(ValueError, match="no observation statistics"):
        fold_policy_file(src, tmp_path / "out.zip")
    with pytest.raises(ValueError, match="must end in .zip"):
        fold_policy_file(src, tmp_path / "out.npz")


def test_gsde_on_the_observation_itself_is_refused():
    """gSDE without a hidden actor layer draws its noise from the observation: folding
    would change the exploration, so it is refused, naming why."""
    register_envs()
    env = gym.make("GardenEel-v1")
    model = algo_class("sac")("MlpPolicy", env, use_sde=True, buffer_size=100, device="cpu",
                               policy_kwargs=dict(net_arch=[]))
    with pytest.raises(ValueError, match="gSDE"):
        input_layers(model, "sac")


def test_statistics_of_another_width_are_refused(tmp_path):
    register_envs()
    env = gym.make("GardenEel-v1")
    d = env.observation_space.shape[0]
    from eelenv.policies import fold_normalization

    with pytest.raises(ValueError, match="statistics"):
        fold_normalization(_model("ppo", env), "ppo", np.zeros(d - 2), np.ones(d - 2))


def test_a_windowed_clone_keeps_its_window_without_episode_start():
    """SB3's loop ``a, s = pol.predict(obs, s)`` passes no episode_start: the clone's
    window must carry on (only state None starts it afresh)."""
    from eelenv.policies import BCPolicy

    pol = BCPolicy(np.zeros(4), np.ones(4), [np.eye(4)[:, :1]], [np.zeros(1)], history=2)
    _, s = pol.predict(np.full((1, 2), 1.0))
    _, s = pol.predict(np.full((1, 2), 5.0), s)
    assert s[0, :, 0].tolist() == [5.0, 1.0]
    _, s = pol.predict(np.full((1, 2), 7.0), s, episode_start=np.array([True]))
    assert s[0, :, 0].tolist() == [7.0, 7.0]
