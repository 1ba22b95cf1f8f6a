"""PettingZoo's own test battery over a list of configurations.

The battery is weak in places (its parallel seed test stops after one step), so
test_env_properties.py adds stricter tests of our own.
"""

from __future__ import annotations

import pytest
from pettingzoo.test import (
    api_test,
    max_cycles_test,
    parallel_api_test,
    parallel_seed_test,
    render_test,
)

from swarm_env import flocking_v0

CONFIGS = [
    dict(n_robots=1, scenario="open"),
    dict(n_robots=2, scenario="open"),
    dict(n_robots=3, scenario="open", frame="random"),
    dict(n_robots=100, scenario="fig7"),
    dict(n_robots=20, scenario="fig9", activation="asynchronous", activation_prob=0.3),
    dict(n_robots=20, scenario="corridor", frame="random"),
    dict(n_robots=30, scenario="fig7", frame="random", activation="asynchronous"),
]
IDS = ["-".join(f"{k}={v}" for k, v in c.items()) for c in CONFIGS]


@pytest.mark.parametrize("config", CONFIGS, ids=IDS)
def test_parallel_api(config: dict) -> None:
    parallel_api_test(flocking_v0.parallel_env(max_cycles=60, **config), num_cycles=50)


@pytest.mark.parametrize("config", CONFIGS, ids=IDS)
def test_parallel_seed(config: dict) -> None:
    parallel_seed_test(lambda: flocking_v0.parallel_env(max_cycles=60, **config))


@pytest.mark.parametrize("config", CONFIGS[:4], ids=IDS[:4])
def test_aec_api(config: dict) -> None:
    api_test(flocking_v0.env(max_cycles=30, **config), num_cycles=20)


def test_max_cycles() -> None:
    # max_cycles_test reads the module's parallel_env/env and passes max_cycles itself.
    max_cycles_test(flocking_v0)


def test_render_rgb_array() -> None:
    render_test(
        lambda render_mode=None: flocking_v0.env(
            n_robots=10, scenario="fig9", max_cycles=20, render_mode=render_mode
        )
    )
