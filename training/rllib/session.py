"""Ray sessions: start or join one, and check the env runners fit its CPUs."""

from __future__ import annotations

import logging
import sys
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    pass

from training.rllib.common import CPUS_PER_ENV_RUNNER


# ---- Ray sessions -----------------------------------------------------------------------------
def start_ray(address: str | None = None, num_cpus: int | None = None) -> bool:
    """Connect to the cluster at ``address``, or start a local Ray; reuse a running session.

    Returns True if this call started (or connected) the session, which its caller then
    shuts down; False if one was running already. An ``address`` is reached as
    ``baselines.fanout.connect_ray`` reaches it, with a timeout: where no Ray answers,
    ``FanOutError`` (one line naming the address) in seconds, not a wait of minutes."""
    import ray

    from baselines.fanout import connect_ray

    # RLlib warns at every build that PPO runs on the new API stack, which is what is meant.
    logging.getLogger("ray.rllib.algorithms.algorithm_config").setLevel(logging.ERROR)
    if ray.is_initialized():
        return False
    if address is not None:
        connect_ray(address, logging_level=logging.ERROR, log_to_driver=False)
    else:
        ray.init(
            num_cpus=num_cpus,
            include_dashboard=False,
            logging_level=logging.ERROR,
            log_to_driver=False,
        )
    return True


def check_runner_cpus(num_env_runners: int, cpus: float, *, started_here: bool) -> str | None:
    """Whether Ray has the CPUs for ``num_env_runners`` remote env runners.

    Each remote env runner is an actor that reserves ``CPUS_PER_ENV_RUNNER`` CPU; the
    driver (its own env runner, and the learner: ``num_learners=0``) is not an actor and
    reserves none of Ray's CPUs (``build_algo`` outside Tune asks for no placement group).
    So ``num_env_runners * CPUS_PER_ENV_RUNNER`` must not exceed the cluster's CPUs, or
    ``build_algo`` waits for actors that never start. ``ValueError`` naming
    ``num_env_runners`` if Ray was started here (its CPUs are all it has); for a cluster
    started elsewhere (which may autoscale) the warning to print, else None."""
    need = num_env_runners * CPUS_PER_ENV_RUNNER
    if need <= cpus:
        return None
    message = (
        f"num_env_runners={num_env_runners} needs {need} CPUs of Ray (one per remote env "
        f"runner; the driver needs none), but Ray has {cpus:g}"
    )
    if started_here:
        raise ValueError(f"{message}: give num_env_runners <= {int(cpus // CPUS_PER_ENV_RUNNER)}")
    return f"{message}: the env runners wait until the cluster has the CPUs"


def ray_cpus() -> float:
    """The CPUs of the running Ray session (``ray.cluster_resources()``)."""
    import ray

    return float(ray.cluster_resources().get("CPU", 0.0))


def check_runners(num_env_runners: int, started: bool, address: str | None) -> None:
    """``check_runner_cpus`` in the running session: raise if Ray was started here on this
    machine, print the warning for a cluster started elsewhere (or a session this process
    was already running, whose origin is not known here)."""
    if num_env_runners == 0:
        return
    here = started and address in (None, "local")
    warning = check_runner_cpus(num_env_runners, ray_cpus(), started_here=here)
    if warning is not None:
        print(f"warning: {warning}", file=sys.stderr, flush=True)
