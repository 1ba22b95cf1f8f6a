"""The attention features extractor: invariance, masks, any N, padding to the trained K."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from gymnasium import spaces
from stable_baselines3 import PPO

from swarm_env import flocking_v0
from training.runs.config import ConfigError, load_config
from training.sb3.features import NeighborAttentionExtractor, pad_observations
from training.sb3.trainer import make_model, make_training_env

K, L = 6, 8
SIZE = 2 + 3 * K + L


def extractor(k: int = K, lidar: int = L, seed: int = 0) -> NeighborAttentionExtractor:
    torch.manual_seed(seed)
    space = spaces.Box(-10, 10, (2 + 3 * k + lidar,), np.float32)
    return NeighborAttentionExtractor(space, k, lidar, scale=3.5, embed_dim=16, n_heads=2)


def observations(n: int, k: int = K, lidar: int = L, seed: int = 1) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    obs = torch.zeros(n, 2 + 3 * k + lidar)
    angle = torch.rand(n, generator=g) * 2 * torch.pi
    obs[:, 0], obs[:, 1] = torch.cos(angle), torch.sin(angle)
    occupied = torch.rand(n, k, generator=g) < 0.7
    slots = (torch.rand(n, k, 2, generator=g) * 2 - 1) * 3.0 * occupied.unsqueeze(-1)
    obs[:, 2 : 2 + 2 * k] = slots.reshape(n, 2 * k)
    obs[:, 2 + 2 * k : 2 + 3 * k] = occupied.float()
    obs[:, 2 + 3 * k :] = torch.rand(n, lidar, generator=g) * 3.5
    return obs


def permute_slots(obs: torch.Tensor, order: torch.Tensor, k: int = K) -> torch.Tensor:
    out = obs.clone()
    n = obs.shape[0]
    slots = obs[:, 2 : 2 + 2 * k].reshape(n, k, 2)[:, order]
    out[:, 2 : 2 + 2 * k] = slots.reshape(n, 2 * k)
    out[:, 2 + 2 * k : 2 + 3 * k] = obs[:, 2 + 2 * k : 2 + 3 * k][:, order]
    return out


def test_output_is_invariant_to_permuting_the_slots() -> None:
    net, obs = extractor(), observations(64)
    with torch.no_grad():
        base = net(obs)
        for seed in range(5):
            order = torch.randperm(K, generator=torch.Generator().manual_seed(seed))
            assert torch.allclose(net(permute_slots(obs, order)), base, atol=1e-5)


def test_output_does_depend_on_the_occupied_slots() -> None:
    # The invariance above would hold for a net that ignored the neighbours altogether.
    net, obs = extractor(), observations(64)
    moved = obs.clone()
    moved[:, 2] += 0.5 * obs[:, 2 + 2 * K]  # move slot 0 where it is occupied
    with torch.no_grad():
        diff = (net(moved) - net(obs)).abs().sum(dim=1)
    occupied = obs[:, 2 + 2 * K] > 0.5
    assert (diff[occupied] > 1e-4).all()
    assert torch.allclose(diff[~occupied], torch.zeros(int((~occupied).sum())), atol=1e-6)


def test_masked_slots_change_nothing() -> None:
    net, obs = extractor(), observations(64)
    empty = obs[:, 2 + 2 * K : 2 + 3 * K] < 0.5
    garbage = obs.clone()
    noise = torch.randn(64, K, 2) * 100
    noise[::3] = float("nan")
    slots = garbage[:, 2 : 2 + 2 * K].reshape(64, K, 2)
    slots[empty] = noise[empty]
    garbage[:, 2 : 2 + 2 * K] = slots.reshape(64, 2 * K)
    with torch.no_grad():
        assert torch.equal(net(garbage), net(obs))


def test_a_robot_that_sees_no_one_gets_finite_features() -> None:
    obs = observations(8)
    obs[:, 2 : 2 + 3 * K] = 0.0
    with torch.no_grad():
        assert torch.isfinite(extractor()(obs)).all()


def test_padding_to_the_trained_k_gives_the_same_features() -> None:
    small, big = 4, K
    obs = observations(32, k=small).numpy()
    padded = pad_observations(obs, small, L, big)
    assert padded.shape == (32, SIZE)
    net = extractor()
    # The same robots written with K slots directly (the last K - small slots empty).
    direct = np.zeros((32, SIZE), np.float32)
    direct[:, :2] = obs[:, :2]
    direct[:, 2 : 2 + 2 * small] = obs[:, 2 : 2 + 2 * small]
    direct[:, 2 + 2 * K : 2 + 2 * K + small] = obs[:, 2 + 2 * small : 2 + 3 * small]
    direct[:, 2 + 3 * K :] = obs[:, 2 + 3 * small :]
    np.testing.assert_array_equal(padded, direct)
    with torch.no_grad():
        assert torch.equal(net(torch.as_tensor(padded)), net(torch.as_tensor(direct)))
    assert pad_observations(padded, K, L, K) is padded


def test_padding_refuses_fewer_slots_or_a_wrong_width() -> None:
    obs = observations(4).numpy()
    with pytest.raises(ValueError, match="cannot pad 6 neighbour slots down to 4"):
        pad_observations(obs, K, L, 4)
    with pytest.raises(ValueError, match="width"):
        pad_observations(obs, 5, L, K)


def test_extractor_checks_its_arguments() -> None:
    space = spaces.Box(-1, 1, (SIZE + 1,), np.float32)
    with pytest.raises(ValueError, match="do not match"):
        NeighborAttentionExtractor(space, K, L, scale=3.5)
    space = spaces.Box(-1, 1, (SIZE,), np.float32)
    with pytest.raises(ValueError, match="multiple of n_heads"):
        NeighborAttentionExtractor(space, K, L, scale=3.5, embed_dim=10, n_heads=4)


def test_config_chooses_the_policy_and_checks_it() -> None:
    cfg = load_config(None, ["policy=attention", "attention.embed_dim=8", "attention.n_heads=2"])
    assert (cfg.policy, cfg.attention.embed_dim) == ("attention", 8)
    assert load_config(None).policy == "mlp"
    with pytest.raises(ConfigError, match="policy"):
        load_config(None, ["policy=transformer"])
    with pytest.raises(ConfigError, match=r"multiple of attention\.n_heads"):
        load_config(None, ["policy=attention", "attention.embed_dim=10", "attention.n_heads=4"])
    with pytest.raises(ConfigError, match=r"\[attention\]"):
        load_config(None, ["attention.width=8"])


def tiny_attention_model(*overrides: str) -> PPO:
    """An untrained PPO with a small attention extractor, on 5 robots (plus ``overrides``)."""
    cfg = load_config(
        None,
        [
            "policy=attention",
            "attention.embed_dim=8",
            "attention.n_heads=2",
            "n_worlds=1",
            "env.n_robots=5",
            "ppo.n_steps=4",
            "ppo.batch_size=20",
            *overrides,
        ],
    )
    venv = make_training_env(cfg, 0)
    try:
        return make_model(cfg, venv)
    finally:
        venv.close()


@pytest.mark.parametrize("n_robots", [10, 100, 1000])
def test_the_same_model_runs_at_any_number_of_robots(n_robots: int) -> None:
    model = tiny_attention_model()
    assert isinstance(model.policy.features_extractor, NeighborAttentionExtractor)
    env = flocking_v0.parallel_env(scenario="open", n_robots=n_robots, max_cycles=3)
    obs, _ = env.reset(seed=0)
    for _ in range(2):
        batch = np.stack([obs[a] for a in env.agents])
        actions, _ = model.predict(batch, deterministic=True)
        assert actions.shape == (n_robots, 2) and np.isfinite(actions).all()
        obs, *_ = env.step(dict(zip(env.agents, actions)))


def test_a_model_runs_in_an_env_with_fewer_neighbour_slots() -> None:
    from training.evaluation.specs import PolicyError, SB3Policy

    model = tiny_attention_model("env.n_neighbors=8")
    env = flocking_v0.parallel_env(scenario="open", n_robots=30, n_neighbors=4)
    obs, _ = env.reset(seed=0)
    policy = SB3Policy(model, env)
    actions = policy(obs)
    batch = pad_observations(np.stack([obs[a] for a in env.agents]), 4, 32, 8)
    expected, _ = model.predict(batch, deterministic=True)
    np.testing.assert_array_equal(np.stack([actions[a] for a in env.agents]), expected)
    # More slots than trained, or another lidar, is still refused.
    for kwargs in ({"n_neighbors": 12}, {"n_neighbors": 4, "n_lidar_rays": 16}):
        with pytest.raises(PolicyError, match="expects observations of shape"):
            SB3Policy(model, flocking_v0.parallel_env(scenario="open", n_robots=30, **kwargs))


def test_the_committed_attention_models_load_through_the_old_module_path() -> None:
    """The committed zips pickle ``training.features.NeighborAttentionExtractor``, the
    path from before training/ had subpackages: they still load, with the extractor of
    ``training.sb3.features``, and act."""
    import zipfile

    import training.features
    from training.sb3.features import NeighborAttentionExtractor

    root = Path(__file__).resolve().parents[1] / "docs/results/models/fig7_attention_s0"
    zips = sorted(root.glob("checkpoints/model_*_steps.zip"))
    assert zips, f"no committed attention checkpoint under {root}"
    with zipfile.ZipFile(zips[0]) as z:
        assert b"training.features" in z.read("data")  # what the zip names
    assert training.features.NeighborAttentionExtractor is NeighborAttentionExtractor
    model = PPO.load(str(zips[0]), device="cpu")
    extractor = model.policy.features_extractor
    assert type(extractor) is NeighborAttentionExtractor
    obs = np.zeros((3, *model.observation_space.shape), dtype=np.float32)
    actions, _ = model.predict(obs, deterministic=True)
    assert actions.shape == (3, 2) and np.isfinite(actions).all()
