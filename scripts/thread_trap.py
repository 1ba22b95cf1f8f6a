"""The thread trap: PPO timesteps/s with one torch thread ("auto") or torch's default ("none").

    python scripts/thread_trap.py auto [TIMESTEPS]
    python scripts/thread_trap.py none [TIMESTEPS]

Run each in a fresh process, in alternating pairs (docs/training.md, "torch's threads").
"""

import sys
import time

from stable_baselines3 import PPO

from training.sb3.vec_env import FlockingVecEnv

threads = None if sys.argv[1] == "none" else "auto"
steps = int(sys.argv[2]) if len(sys.argv) > 2 else 40_960
venv = FlockingVecEnv(
    n_worlds=8, seed=0, n_robots=20, scenario="fig7", max_cycles=300, torch_threads=threads
)
model = PPO("MlpPolicy", venv, n_steps=128, batch_size=1024, seed=0, device="cpu")
t = time.perf_counter()
model.learn(steps)
print(f"{model.num_timesteps / (time.perf_counter() - t):,.0f} timesteps/s")
