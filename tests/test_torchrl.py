"""training.torchrl.env: the batched TorchRL env over the world arrays, against PettingZoo."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import Any, cast

import pytest

pytest.importorskip("torchrl")
pytest.importorskip("tensordict")

import numpy as np
import torch
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs

from swarm_env import flocking_v0
from swarm_env.rewards import TERMS
from training.torchrl.env import (
    GROUP,
    Adapter,
    FlockingTorchRLEnv,
    compare_rates,
    rollout_rate,
)

ROOT = Path(__file__).resolve().parents[1]
KW: dict[str, Any] = {"n_robots": 5, "scenario": "fig7", "max_cycles": 6}


def random_actions(rng: np.random.Generator, w: int, n: int) -> torch.Tensor:
    # Some components beyond [-1, 1]: the world clips them, through both adapters alike.
    return torch.from_numpy(rng.uniform(-1.3, 1.3, (w, n, 2)).astype(np.float32))


def pz_infos_terms(infos: dict[str, dict[str, Any]], agents: list[str]) -> np.ndarray:
    """(N, len(TERMS)) float32 reward terms from the PettingZoo infos."""
    return np.array([[infos[a][t] for t in TERMS] for a in agents], dtype=np.float32)


def stacked(obs: dict[str, np.ndarray]) -> np.ndarray:
    """A PettingZoo observation dict as an (N, obs) array in agent order."""
    return np.stack([obs[f"robot_{i}"] for i in range(len(obs))])


def test_check_env_specs_passes() -> None:
    env = FlockingTorchRLEnv(2, seed=0, **KW)
    check_env_specs(env)
    # Across an episode end too (max_cycles=2 < the rollout's length).
    check_env_specs(FlockingTorchRLEnv(3, seed=1, **{**KW, "max_cycles": 2}))


def test_keys_shapes_and_dtypes() -> None:
    env = FlockingTorchRLEnv(3, **KW)
    td = env.reset()
    obs_dim = env.params.obs_dim
    assert td.batch_size == torch.Size([3])
    assert td[GROUP].batch_size == torch.Size([3, 5])
    assert td[GROUP, "observation"].shape == (3, 5, obs_dim)
    assert td[GROUP, "observation"].dtype == torch.float32
    assert td["state"].shape == (3, env.worlds[0].state_size)
    for key in ("done", "terminated", "truncated"):
        assert td[key].shape == (3, 1) and td[key].dtype == torch.bool
        assert td[GROUP, key].shape == (3, 5, 1) and td[GROUP, key].dtype == torch.bool
    for term in TERMS:
        assert td[GROUP, "info", term].shape == (3, 5, 1)
    assert td[GROUP, "info", "contact"].dtype == torch.bool
    spec = env.full_action_spec[GROUP, "action"]
    assert spec.shape == (3, 5, 2)
    assert torch.all(spec.space.low == -1) and torch.all(spec.space.high == 1)
    assert env.full_reward_spec[GROUP, "reward"].shape == (3, 5, 1)
    assert env.group_map == {GROUP: [f"robot_{i}" for i in range(5)]}


def test_replays_pettingzoo_bit_for_bit_over_two_episodes() -> None:
    """World w replays parallel_env(**kw) after reset(seed=seed + w): observations, rewards,
    reward terms, contacts, state and flags, through an automatic reset (no seed: each
    world's generator goes on)."""
    seed, w_count, n = 11, 2, KW["n_robots"]
    env = FlockingTorchRLEnv(w_count, **KW)
    env.set_seed(seed)
    pzs = [flocking_v0.parallel_env(**KW) for _ in range(w_count)]
    pz_obs = [pz.reset(seed=seed + w)[0] for w, pz in enumerate(pzs)]
    agents = list(pzs[0].possible_agents)
    td = env.reset()
    rng = np.random.default_rng(0)
    for step in range(2 * KW["max_cycles"]):
        for w, pz in enumerate(pzs):
            expected = np.stack([pz_obs[w][a] for a in agents])
            assert np.array_equal(td[GROUP, "observation"][w].numpy(), expected), (step, w)
            assert np.array_equal(td["state"][w].numpy(), pz.state())
        actions = random_actions(rng, w_count, n)
        td.set((GROUP, "action"), actions)
        out, td = env.step_and_maybe_reset(td)
        nxt = out["next"]
        for w, pz in enumerate(pzs):
            obs, rew, term, trunc, infos = pz.step(dict(zip(agents, actions[w].numpy())))
            got = nxt[GROUP, "observation"][w].numpy()
            assert np.array_equal(got, np.stack([obs[a] for a in agents]))
            want_rew = np.array([rew[a] for a in agents], dtype=np.float32)
            assert np.array_equal(nxt[GROUP, "reward"][w, :, 0].numpy(), want_rew)
            got_terms = np.concatenate([nxt[GROUP, "info", t][w].numpy() for t in TERMS], 1)
            assert np.array_equal(got_terms, pz_infos_terms(infos, agents))
            contacts = [infos[a]["contact"] for a in agents]
            assert nxt[GROUP, "info", "contact"][w, :, 0].tolist() == contacts
            assert np.array_equal(nxt["state"][w].numpy(), pz.state())
            ended = trunc[agents[0]]
            assert bool(nxt["truncated"][w]) == ended == bool(nxt["done"][w])
            assert nxt[GROUP, "truncated"][w].all() == ended
            assert not nxt["terminated"].any() and not any(term.values())
            pz_obs[w] = pz.reset()[0] if ended else obs


def test_set_seed_rule_and_seeds_used_once() -> None:
    def first_obs(seed: int | None, w_count: int = 3) -> torch.Tensor:
        env = FlockingTorchRLEnv(w_count, seed=seed, **KW)
        return env.reset()[GROUP, "observation"]

    a, b = first_obs(5), first_obs(5)
    assert torch.equal(a, b)
    assert not torch.equal(a[0], a[1])  # seed + w: the worlds differ
    # World 1 of seed 5 is world 0 of seed 6.
    assert torch.equal(first_obs(5)[1], first_obs(6)[0])
    # The seed is used once: a second full reset continues each world's generator.
    env = FlockingTorchRLEnv(2, seed=5, **KW)
    first = env.reset()[GROUP, "observation"]
    second = env.reset()[GROUP, "observation"]
    assert not torch.equal(first, second)
    pz = flocking_v0.parallel_env(**KW)
    pz.reset(seed=5)
    again = pz.reset()[0]
    assert np.array_equal(second[0].numpy(), np.stack([again[a] for a in pz.possible_agents]))


def test_partial_reset_resets_only_the_chosen_worlds() -> None:
    seed = 3
    env = FlockingTorchRLEnv(3, seed=seed, **{**KW, "max_cycles": 50})
    td = env.reset()
    rng = np.random.default_rng(1)
    for _ in range(4):
        td.set((GROUP, "action"), random_actions(rng, 3, 5))
        td = env.step(td)["next"].clone()
    before = td[GROUP, "observation"].clone()
    positions = [w.positions.copy() for w in env.worlds]
    env.set_seed(100)  # pending for every world, used only by the worlds reset
    reset = torch.tensor([[False], [True], [False]])
    out = env.reset(td.set("_reset", reset))
    assert [w.t for w in env.worlds] == [4, 0, 4]
    for w in (0, 2):
        assert np.array_equal(env.worlds[w].positions, positions[w])
        assert torch.equal(out[GROUP, "observation"][w], before[w])
    kw = {**KW, "max_cycles": 50}
    pz = flocking_v0.parallel_env(**kw)
    assert np.array_equal(out[GROUP, "observation"][1].numpy(), stacked(pz.reset(seed=101)[0]))
    # A full reset: worlds 0 and 2 use the seeds still pending for them (100 + w); world 1
    # used its seed and continues its generator, as PettingZoo's reset() without a seed.
    out = env.reset(TensorDict({(GROUP, "_reset"): torch.ones(3, 5, 1, dtype=torch.bool)}, [3]))
    assert [w.t for w in env.worlds] == [0, 0, 0]
    wants = [
        stacked(flocking_v0.parallel_env(**kw).reset(seed=100)[0]),
        stacked(pz.reset()[0]),
        stacked(flocking_v0.parallel_env(**kw).reset(seed=102)[0]),
    ]
    for w, want in enumerate(wants):
        assert np.array_equal(out[GROUP, "observation"][w].numpy(), want), w


def test_agents_reset_key_alone_resets_its_worlds() -> None:
    env = FlockingTorchRLEnv(2, seed=0, **{**KW, "max_cycles": 50})
    td = env.reset()
    td.set((GROUP, "action"), torch.zeros(2, 5, 2))
    env.step(td)
    agents_reset = torch.zeros(2, 5, 1, dtype=torch.bool)
    agents_reset[0] = True
    env.reset(TensorDict({(GROUP, "_reset"): agents_reset}, [2]))
    assert [w.t for w in env.worlds] == [0, 1]


def test_reward_terms_at_reset_are_zero_and_match_pettingzoo() -> None:
    env = FlockingTorchRLEnv(2, seed=4, **KW)
    td = env.reset()
    for term in TERMS:
        assert torch.equal(td[GROUP, "info", term], torch.zeros(2, 5, 1))
    assert not td[GROUP, "info", "contact"].any()
    pz = flocking_v0.parallel_env(**KW)
    _, infos = pz.reset(seed=4)
    agents = list(pz.possible_agents)
    for term in TERMS:  # reset infos carry the terms: they agree with ours
        want = np.array([infos[a][term] for a in agents], dtype=np.float32)
        assert np.array_equal(td[GROUP, "info", term][0, :, 0].numpy(), want)


def test_metrics_at_episode_end_equal_flockingenv_metrics_and_nan_otherwise() -> None:
    seed, kw = 2, {**KW, "max_cycles": 4}
    env = FlockingTorchRLEnv(2, seed=seed, **kw)
    td = env.reset()
    assert all(torch.isnan(v).all() for v in td["metrics"].values())
    pzs = [flocking_v0.parallel_env(**kw) for _ in range(2)]
    for w, pz in enumerate(pzs):
        pz.reset(seed=seed + w)
    agents = list(pzs[0].possible_agents)
    rng = np.random.default_rng(7)
    for step in range(kw["max_cycles"]):
        actions = random_actions(rng, 2, 5)
        td.set((GROUP, "action"), actions)
        nxt = env.step(td)["next"]
        for w, pz in enumerate(pzs):
            pz.step(dict(zip(agents, actions[w].numpy())))
        if step < kw["max_cycles"] - 1:
            assert all(torch.isnan(v).all() for v in nxt["metrics"].values())
            td = nxt.clone()
    assert nxt["done"].all()
    for w, pz in enumerate(pzs):
        want = pz.metrics()
        assert set(nxt["metrics"].keys()) == set(want)
        for name, value in want.items():
            got = nxt["metrics", name][w].numpy()
            np.testing.assert_array_equal(got, np.asarray(value, dtype=np.float64), err_msg=name)
        assert nxt["metrics", "t"][w] == kw["max_cycles"]


def test_truncation_after_max_cycles_and_no_step_after_it() -> None:
    env = FlockingTorchRLEnv(2, seed=0, **KW)
    td = env.reset()
    for step in range(1, KW["max_cycles"] + 1):
        td.set((GROUP, "action"), torch.zeros(2, 5, 2))
        nxt = env.step(td)["next"]
        last = step == KW["max_cycles"]
        assert nxt["truncated"].all() == last and nxt["done"].all() == last
        assert not nxt["done"].any() or last
        assert nxt[GROUP, "done"].all() == last
        assert not nxt["terminated"].any() and not nxt[GROUP, "terminated"].any()
        td = nxt.clone()
    positions = env.worlds[0].positions.copy()
    td.set((GROUP, "action"), torch.zeros(2, 5, 2))
    with pytest.raises(RuntimeError, match=r"world 0.*reset"):
        env.step(td)
    assert np.array_equal(env.worlds[0].positions, positions)
    assert env.worlds[1].t == KW["max_cycles"]


def test_rollout_with_a_torchrl_policy_across_resets() -> None:
    from tensordict.nn import TensorDictModule
    from torchrl.modules import MultiAgentMLP

    env = FlockingTorchRLEnv(2, seed=0, **{**KW, "max_cycles": 3})
    net = torch.nn.Sequential(
        MultiAgentMLP(
            n_agent_inputs=env.params.obs_dim,
            n_agent_outputs=2,
            n_agents=5,
            centralised=False,
            share_params=True,
            depth=1,
            num_cells=16,
        ),
        torch.nn.Tanh(),
    )
    policy = TensorDictModule(net, in_keys=[(GROUP, "observation")], out_keys=[(GROUP, "action")])
    with torch.no_grad():
        data = env.rollout(7, policy, break_when_any_done=False)
    assert data.batch_size == torch.Size([2, 7])
    assert data[GROUP, "action"].shape == (2, 7, 5, 2)
    ends = data["next", "done"][..., 0]
    assert ends[:, 2].all() and ends[:, 5].all() and ends.sum() == 4
    # After each end the next step starts a fresh episode (TorchRL reset the worlds).
    assert data["next", "metrics", "t"][:, 2].eq(3).all()
    assert torch.isnan(data["next", "metrics", "t"][:, 3]).all()
    assert torch.isfinite(data["next", GROUP, "reward"]).all()


def test_bad_inputs_raise_one_line_errors() -> None:
    with pytest.raises(ValueError, match="n_robots") as e:
        FlockingTorchRLEnv(2, n_robots=0)
    assert "\n" not in str(e.value)
    with pytest.raises(ValueError, match="n_worlds"):
        FlockingTorchRLEnv(0, **KW)
    with pytest.raises(TypeError, match="n_robot"):
        FlockingTorchRLEnv(2, n_robot=5)
    env = FlockingTorchRLEnv(2, seed=0, **KW)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(TensorDict({(GROUP, "action"): torch.zeros(2, 5, 2)}, [2]))
    td = env.reset()
    bad = torch.zeros(2, 5, 2)
    bad[1, 3, 0] = float("nan")
    positions = [w.positions.copy() for w in env.worlds]
    with pytest.raises(ValueError, match="world 1, robot 3") as e:
        env.step(td.set((GROUP, "action"), bad))
    assert "\n" not in str(e.value)
    assert all(np.array_equal(w.positions, p) for w, p in zip(env.worlds, positions, strict=True))
    assert [w.t for w in env.worlds] == [0, 0]
    with pytest.raises(ValueError, match="seed"):
        env.set_seed(-1)


def test_rollout_rate_reports_both_adapters() -> None:
    pytest.importorskip("stable_baselines3")  # the raw VecEnv it compares with
    adapters: tuple[Adapter, ...] = ("torchrl", "vecenv")
    for adapter in adapters:
        r = rollout_rate(2, 5, steps=3, repeats=2, adapter=adapter)
        assert r["adapter"] == adapter and r["robot_steps_per_s"] > 0
        assert len(r["repeat_s"]) == 2
    with pytest.raises(ValueError, match="adapter"):
        rollout_rate(2, 5, steps=3, adapter=cast(Adapter, "pettingzoo"))
    row = compare_rates(2, 5, rounds=2, steps=3, repeats=1)
    assert [len(v) for v in row["rounds"].values()] == [2, 2]
    assert row["ratio"] == round(
        row["torchrl_robot_steps_per_s"] / row["vecenv_robot_steps_per_s"], 3
    )


def test_import_training_and_swarm_env_stay_light() -> None:
    code = (
        "import sys, swarm_env, training, training.sb3.vec_env\n"
        "heavy = [m for m in ('torchrl', 'tensordict', 'benchmarl') if m in sys.modules]\n"
        "print(heavy)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True
    )
    assert out.stdout.strip() == "[]"


@pytest.mark.parametrize(
    ("module", "missing", "hint"),
    [
        ("training.torchrl.env", "tensordict", 'pip install -e ".[torchrl]"'),
        ("training.torchrl.benchmarl", "benchmarl", 'pip install -e ".[benchmarl]"'),
    ],
)
def test_importing_an_adapter_without_its_extra_names_the_extra(
    module: str, missing: str, hint: str
) -> None:
    # The package is made unimportable in a child process (None in sys.modules).
    code = f"import sys; sys.modules[{missing!r}] = None; import {module}"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 1
    last = out.stderr.strip().splitlines()[-1]
    assert last.startswith("ModuleNotFoundError: ") and hint in last, out.stderr
    assert f"({missing} is not installed)" in last
