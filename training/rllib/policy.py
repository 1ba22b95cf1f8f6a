"""The policy of an RLlib checkpoint (``rllib:PATH``): its actors, stacked, acting on a batch."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from baselines.base import BatchPolicy, observation_batch

if TYPE_CHECKING:
    pass

from training.rllib.checkpoints import is_checkpoint, read_info
from training.rllib.common import CHECKPOINT_FILE, MODEL_DIR, SHARED, require_ray


# ---- the policy of a checkpoint ---------------------------------------------------------------
def module_dir(checkpoint: Path, module_id: str) -> Path:
    """Where an Algorithm checkpoint keeps the RLModule ``module_id``."""
    return checkpoint / "learner_group" / "learner" / "rl_module" / module_id


class RLlibPolicy(BatchPolicy):
    """The deterministic policy of RLlib PPO modules, acting for every robot at once.

    The robots' observations are stacked into one ``(N, obs_dim)`` tensor; the actor
    (encoder and policy head) maps it to the Gaussian's inputs in one batched pass: the
    module's own ``forward_inference`` for a shared module; for one module per robot, the
    modules' actor layers stacked into ``(N, out, in)`` weights, so that robot ``i``'s row
    goes through module ``i``'s layers in the same pass. The action is the Gaussian's mean,
    mapped to the action space as RLlib's env runners do (``normalize_actions``:
    ``low + (a + 1) (high - low) / 2``, clipped to the bounds).
    """

    def __init__(self, modules: Mapping[str, Any], info: Mapping[str, Any], env: Any, name: str):
        params = env.unwrapped.params
        if params.obs_dim != int(info["obs_dim"]):
            raise ValueError(
                f"policy {name!r} expects observations of size {info['obs_dim']}, the env gives "
                f"{params.obs_dim}: match n_neighbors/n_lidar_rays to its training config"
            )
        if info["policies"] == "independent" and params.n_robots != int(info["n_robots"]):
            raise ValueError(
                f"policy {name!r} has one module per robot for {info['n_robots']} robots; the "
                f"env has {params.n_robots}"
            )
        space = env.action_space(env.possible_agents[0])
        self.low = np.asarray(space.low, dtype=np.float64)
        self.high = np.asarray(space.high, dtype=np.float64)
        self.act_dim = int(np.prod(space.shape))
        self.modules = modules
        self.shared = info["policies"] == "shared"
        self.name = name
        # One module per robot: the module ids, in the order of the stacked layers' rows.
        self.names: list[str] | None = None if self.shared else [str(m) for m in info["modules"]]
        self.layers = None if self.shared else _stack_actors([modules[m] for m in info["modules"]])

    def act(self, observations: np.ndarray) -> np.ndarray:
        """``(N, obs_dim)`` observations -> ``(N, act_dim)`` actions (float64)."""
        import torch

        x = torch.as_tensor(np.asarray(observations, dtype=np.float32))
        with torch.no_grad():
            if self.layers is None:
                out = self.modules[SHARED].forward_inference({"obs": x})["action_dist_inputs"]
            else:
                out = x
                for layer in self.layers:
                    out = layer(out)
        mean = out[..., : self.act_dim].double().numpy()
        action = self.low + (mean + 1.0) * (self.high - self.low) / 2.0
        return np.clip(action, self.low, self.high)

    def __call__(self, observations: Mapping[str, Any]) -> dict[str, Any]:
        """Observation dict -> action dict, one batched pass for all robots.

        With one module per robot, the rows are stacked in the modules' order and each
        action goes back to its robot by name, whatever the order of the dict's keys;
        ``ValueError`` if the robots are not the modules'."""
        if self.names is None:
            return super().__call__(observations)
        keys = list(observations)
        if not keys:
            return {}
        if set(keys) != set(self.names) or len(keys) != len(self.names):
            raise ValueError(
                f"policy {self.name!r} has one module per robot for {self.names[0]}.."
                f"{self.names[-1]}; the observations are of {sorted(keys)}"
            )
        _, batch = observation_batch({m: observations[m] for m in self.names})
        actions = self.act(batch)
        row = {m: i for i, m in enumerate(self.names)}
        return {a: actions[row[a]] for a in keys}


def _actor_layers(module: Any) -> list[Any]:
    """The actor's layers of a default PPO module (``vf_share_layers=False``), in order."""
    try:
        encoder = module.encoder.actor_encoder.net.mlp
        head = module.pi.net.mlp
    except AttributeError:
        raise ValueError(
            "independent policies: only RLlib's default PPO module with separate actor "
            "and critic layers is supported"
        ) from None
    return [*encoder, *head]


def _stack_actors(modules: list[Any]) -> list[Any]:
    """The actors of ``modules`` as one batched network: row i through module i's layers."""
    import torch

    per_module = [_actor_layers(m) for m in modules]
    shapes = {tuple(type(layer).__name__ for layer in layers) for layers in per_module}
    if len(shapes) != 1:
        raise ValueError("independent policies: the modules' actors differ in their layers")
    stacked: list[Any] = []
    for column in zip(*per_module):
        if isinstance(column[0], torch.nn.Linear):
            weight = torch.stack([layer.weight.detach() for layer in column])  # (N, out, in)
            bias = torch.stack([layer.bias.detach() for layer in column])  # (N, out)
            stacked.append(_BatchedLinear(weight, bias))
        else:  # an activation, elementwise: the same for every row
            stacked.append(column[0])
    return stacked


class _BatchedLinear:
    """``N`` linear layers applied row-wise: ``y[i] = W[i] x[i] + b[i]``."""

    def __init__(self, weight: Any, bias: Any) -> None:
        self.weight = weight
        self.bias = bias

    def __call__(self, x: Any) -> Any:
        import torch

        return torch.einsum("noi,ni->no", self.weight, x) + self.bias


def resolve_checkpoint(spec: str, raw: str) -> Path:
    """The checkpoint folder of ``rllib:PATH``: PATH itself, or a run folder's
    ``rllib_model/`` (a run that did not finish: what its ``status.json`` says, and the
    checkpoint to use instead). ``FileNotFoundError``/``ValueError`` naming ``spec``."""
    from training.runs.folder import STATUS_FILE, read_status

    path = Path(raw).expanduser()
    if not path.exists():
        raise FileNotFoundError(f"policy {spec!r}: {str(path)!r} does not exist")
    if is_checkpoint(path):
        return path
    if path.is_dir() and is_checkpoint(path / MODEL_DIR):
        return path / MODEL_DIR
    status = read_status(path) if path.is_dir() else None
    if status is not None:
        state = status.get("state")
        ckpt = status.get("checkpoint")
        where = f"run {path} is {state!r} ({STATUS_FILE}) and has no {MODEL_DIR}/"
        if ckpt:
            raise FileNotFoundError(f"policy {spec!r}: {where}; evaluate rllib:{path / ckpt}")
        raise FileNotFoundError(f"policy {spec!r}: {where} and no checkpoint")
    raise ValueError(
        f"policy {spec!r}: {str(path)!r} is not an RLlib checkpoint (a folder with "
        f"{CHECKPOINT_FILE}) nor a run folder holding {MODEL_DIR}/"
    )


def load_modules(spec: str, checkpoint: Path) -> tuple[dict[str, Any], dict[str, Any]]:
    """The RLModules of a checkpoint (no Ray session needed) and its ``swarm_env.json``."""
    info = read_info(checkpoint, f"policy {spec!r}")
    require_ray(f"policy {spec!r}")
    import torch
    from ray.rllib.core.rl_module.rl_module import RLModule

    # One small forward pass per step: torch's default of a thread per core only makes the
    # threads fight over the cores the env steps on; a count the process chose is kept
    # (training.sb3.vec_env.torch_threads_are_default, without importing SB3).
    chosen = any(os.environ.get(v) for v in ("OMP_NUM_THREADS", "MKL_NUM_THREADS"))
    if not chosen and torch.get_num_threads() == torch.get_num_interop_threads():
        torch.set_num_threads(1)
    modules: dict[str, Any] = {}
    for module_id in info["modules"]:
        where = module_dir(checkpoint, module_id)
        try:
            module: Any = RLModule.from_checkpoint(str(where.resolve()))
        except Exception as e:  # a missing or foreign module: the checkpoint is unusable
            from training.runs.folder import first_line

            raise ValueError(
                f"policy {spec!r}: cannot load module {module_id!r} from {where}: {first_line(e)}"
            ) from None
        module.eval()
        modules[module_id] = module
    return modules, info
