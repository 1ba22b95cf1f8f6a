"""Run independent tasks in this process, in a local process pool, or as Ray remote tasks.

One executor for every command that runs many independent episodes (``swarm-env sweep``,
``swarm-env evaluate``, ``swarm-env reproduce``)::

    results = fan_out(run_task, tasks, jobs=4)                 # 4 local processes
    results = fan_out(run_task, tasks, ray_address="auto")     # a running Ray cluster

The results come back in task order whatever the mode, and a task's result depends only on
the task (each carries its own seed), so the same tasks give the same results in one
process, with ``jobs=N`` or on Ray: the commands' tables do not depend on where they ran.

Modes:

- ``jobs=1`` and no ``ray_address``: every task in this process, one after the other.
- ``jobs=N > 1``: a ``concurrent.futures.ProcessPoolExecutor`` of ``min(N, len(tasks))``
  processes (more would only start and idle).
- ``ray_address``: each task a Ray remote task of one CPU, ``ray.init(address=...)`` with
  Ray's meanings: ``"auto"`` an existing cluster (started with ``ray start --head``),
  ``"local"`` a new Ray on this machine, ``"ray://HOST:PORT"`` a Ray client, ``HOST:PORT``
  a cluster's address. If this process already runs Ray (``ray.is_initialized()``), that
  Ray is used and left running; a Ray started here is shut down at the end. Ray is imported
  on this path only: ``import baselines`` never imports it.

``fn`` and the tasks must be picklable for the last two modes (``fn`` a module-level
function, importable by the workers: on a cluster, the package must be installed on every
node); this is checked for every task before the first one is sent. A task that raises
ends the fan-out with a ``TaskError`` naming the task, its ``cause`` the task's exception
(and ``traceback`` its traceback, a worker's included: ``failure_text`` prints both);
if several fail, the first in task order is named, as a run in one process would (the tasks
after it are cancelled, those before it are waited for).

No worker outlives the fan-out. A pool worker watches the process that started it: on Linux
the kernel kills it when that process dies (``PR_SET_PDEATHSIG``), elsewhere a thread of the
worker sees it reparented and exits within half a second, so a parent killed outright
(SIGKILL, a crash) leaves nothing behind. While the fan-out runs, SIGTERM (at its default
disposition) raises ``Interrupted`` in this process, as SIGINT raises ``KeyboardInterrupt``;
either one stops the running tasks (their workers are terminated, then killed) before it
propagates, and a Ray session started here is shut down. Workers ignore SIGINT: Ctrl-C in a
terminal reaches the whole process group, and this process alone decides what to stop.

Connecting to Ray (``connect_ray``) first checks, with a timeout (``RAY_CONNECT_TIMEOUT_S``),
that something answers at the cluster's address: an address where nothing listens is a
``FanOutError`` at once, not Ray's own retries for minutes.
"""

from __future__ import annotations

import contextlib
import os
import pickle
import signal
import socket
import sys
import threading
import time
import traceback
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from types import FrameType
from typing import Any, TypeVar

T = TypeVar("T")
R = TypeVar("R")

RAY_EXTRA = 'pip install -e ".[rllib]"'
RAY_ADDRESS_HELP = (
    "run the episodes as Ray tasks: 'auto' (a cluster started with `ray start --head`), "
    "'local' (a new Ray on this machine), HOST:PORT or ray://HOST:PORT"
)


RAY_CONNECT_TIMEOUT_S = 10.0
"""How long ``connect_ray`` waits for a TCP answer at a Ray address (and ``ray.init`` gets
one attempt to reach the cluster's GCS there, not Ray's default of about twenty)."""
WORKER_STOP_S = 2.0
"""How long stopped pool workers get to exit on SIGTERM before they are killed."""


class FanOutError(RuntimeError):
    """The fan-out could not start: Ray missing, a bad address, a task that cannot be sent."""


class Interrupted(KeyboardInterrupt):
    """SIGTERM (or SIGINT) stopped a fan-out; its workers are gone by the time it is raised.

    A ``KeyboardInterrupt``, so that what ends a command on Ctrl-C ends it on SIGTERM too;
    ``signum`` is the signal and ``exit_code`` the shell's ``128 + signum`` (143 for
    SIGTERM)."""

    def __init__(self, signum: int) -> None:
        self.signum = signum
        self.exit_code = 128 + signum
        super().__init__(f"interrupted by {signal.Signals(signum).name}")


class TaskError(FanOutError):
    """A task raised; the message names the task, ``cause`` is the task's exception.

    ``traceback`` is the cause's traceback as text: where it was raised, in this process,
    a pool worker or a Ray worker (a worker's traceback is its text, chained as the cause's
    ``__cause__``, as ``concurrent.futures`` does)."""

    def __init__(self, message: str, label: str, cause: BaseException) -> None:
        super().__init__(message)
        self.label = label
        self.cause = cause

    @property
    def traceback(self) -> str:
        """The cause's traceback as text, its chained causes included (see the class docstring)."""
        return "".join(traceback.format_exception(self.cause))


class RemoteTraceback(Exception):
    """The traceback text of an exception raised in a Ray worker."""

    def __init__(self, text: str) -> None:
        super().__init__(text)
        self.text = text

    def __str__(self) -> str:
        return self.text


def failure_text(prog: str, error: TaskError, brief: tuple[type[BaseException], ...] = ()) -> str:
    """What a command prints for a failed task: ``"PROG: task ... failed: ..."``, after the
    cause's traceback unless the cause is one of ``brief`` (faults whose message says it
    all, such as a policy breaking the API): a genuine bug keeps its traceback."""
    line = f"{prog}: {error}"
    if isinstance(error.cause, brief):
        return line
    return f"{error.traceback.rstrip()}\n{line}"


def require_ray() -> Any:
    """The ``ray`` module, or ``FanOutError`` with one line naming the extra to install."""
    try:
        import ray
    except ImportError as e:
        raise FanOutError(
            f"--ray-address needs Ray ({type(e).__name__}: {e}); install it with: {RAY_EXTRA}"
        ) from None
    return ray


def check_ray_address(address: str) -> str:
    """``address`` if it can be a Ray address (non-empty, no spaces), else ``FanOutError``.

    Whether a cluster answers there is only known when ``ray.init`` connects."""
    if not isinstance(address, str) or not address.strip() or any(c.isspace() for c in address):
        raise FanOutError(
            f"--ray-address {address!r}: expected 'auto', 'local', HOST:PORT or ray://HOST:PORT"
        )
    return address


def ray_endpoint(address: str) -> tuple[str, int] | None:
    """The (host, port) that ``ray.init(address=address)`` connects to, or None when that
    is not known here: ``"local"`` (Ray starts on this machine), ``"auto"`` with no cluster
    recorded (``ray.init`` says so), an address Ray will refuse itself.

    ``"auto"`` is what Ray makes of it: ``RAY_ADDRESS``, else the cluster that the last
    ``ray start`` on this machine recorded; ``ray://HOST:PORT`` is its client server."""
    if address == "local":
        return None
    if address == "auto":
        found = os.environ.get("RAY_ADDRESS") or None
        if found is None:
            try:
                from ray._private.services import canonicalize_bootstrap_address

                found = canonicalize_bootstrap_address("auto")
            except Exception:  # none recorded, or Ray's internals moved: ray.init decides
                return None
        if not found or found in ("auto", "local"):
            return None
        address = found
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    host = host.strip("[]")  # [::1]:6379
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        return None
    return host, int(port)


def check_reachable(address: str, timeout: float = RAY_CONNECT_TIMEOUT_S) -> None:
    """``FanOutError`` (one line) unless something accepts a TCP connection, within
    ``timeout`` seconds, where ``ray.init(address=address)`` would connect
    (``ray_endpoint``); nothing is checked where that is not known."""
    endpoint = ray_endpoint(address)
    if endpoint is None:
        return
    host, port = endpoint
    try:
        with socket.create_connection((host, port), timeout=timeout):
            pass
    except TimeoutError:
        reason = f"no answer within {timeout:g} s"
    except OSError as e:  # refused, no route, an unknown host
        reason = e.strerror or type(e).__name__
    else:
        return
    raise FanOutError(f"--ray-address {address}: cannot reach Ray at {host}:{port} ({reason})")


def connect_ray(address: str, timeout: float = RAY_CONNECT_TIMEOUT_S, **init: Any) -> bool:
    """``ray.init(address=address, **init)`` unless this process runs Ray already; True if
    this call started or connected the session (the caller shuts it down), else False.

    The address is checked first (``check_reachable``), and ``ray.init`` tries the
    cluster's GCS once rather than Ray's default of about twenty times, half a minute each:
    an address where no Ray answers is a ``FanOutError`` in seconds. So is anything else
    ``ray.init`` raises (no cluster recorded for ``"auto"``, a refused token, a version
    clash): one line naming the address."""
    ray = require_ray()
    if ray.is_initialized():
        return False
    check_reachable(address, timeout)
    try:
        with _env(RAY_GCS_WAIT, "1" if ray_endpoint(address) else None):
            ray.init(address=address, **init)
    except Exception as e:
        text = str(e).splitlines()[0] if str(e) else ""
        raise FanOutError(
            f"--ray-address {address}: cannot start or reach Ray ({type(e).__name__}: {text})"
        ) from None
    return True


RAY_GCS_WAIT = "RAY_gcs_server_port_wait_time_s"
"""Ray's count of attempts (about one a second) to reach a cluster's GCS on connecting."""


@contextlib.contextmanager
def _env(name: str, value: str | None) -> Iterator[None]:
    """``os.environ[name] = value`` inside the block, unless ``value`` is None or the
    variable is set already (the user's choice stands)."""
    if value is None or name in os.environ:
        yield
        return
    os.environ[name] = value
    try:
        yield
    finally:
        os.environ.pop(name, None)


def check_mode(jobs: int, ray_address: str | None) -> None:
    """``FanOutError`` for a bad combination: ``jobs`` not an int >= 1, or ``jobs > 1`` with
    ``ray_address`` (Ray decides how many tasks run at once: one per free CPU of the
    cluster); also checks the address and that Ray is installed."""
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise FanOutError(f"--jobs {jobs!r}: expected an int >= 1")
    if ray_address is not None:
        if jobs != 1:
            raise FanOutError(
                f"--jobs {jobs} and --ray-address: choose one (on Ray, as many episodes run "
                "at once as the cluster has free CPUs)"
            )
        check_ray_address(ray_address)
        require_ray()


def fan_out(
    fn: Callable[[T], R],
    tasks: Sequence[T],
    *,
    jobs: int = 1,
    ray_address: str | None = None,
    progress: bool = True,
    desc: str = "tasks",
    unit: str = "task",
    label: Callable[[T], str] = repr,
) -> list[R]:
    """``[fn(t) for t in tasks]``, in task order, run as the module docstring says.

    Args:
        fn: the work of one task (module-level, so that workers can import it).
        tasks: the tasks; each is pickled on its own for a worker.
        jobs: local processes (1: this process). Not with ``ray_address``.
        ray_address: run on Ray at this address instead (``"auto"``, ``"local"``, ...).
        progress: a tqdm bar (on stderr) over finished tasks.
        desc: the bar's description; it also begins the messages of ``FanOutError``.
        unit: the bar's unit (what a task is called, e.g. ``"episode"``).
        label: a task's name in error messages.

    Raises:
        FanOutError: a bad ``jobs``/``ray_address``, Ray not installed, a task or ``fn``
            that cannot be pickled (before any task runs).
        TaskError: a task raised (the first in task order that did; the tasks after it are
            cancelled).
    """
    check_mode(jobs, ray_address)
    tasks = list(tasks)
    from tqdm import tqdm

    bar = tqdm(total=len(tasks), desc=desc, unit=unit, disable=not progress)
    try:
        with _sigterm_raises():  # Interrupted, once the running tasks are stopped
            if ray_address is not None:
                return _on_ray(fn, tasks, ray_address, bar, desc, label)
            if jobs > 1:  # checked whatever the count, so that a mistake shows on a small run
                _check_picklable(fn, tasks, pickle.dumps, desc, label)
            if jobs == 1 or len(tasks) <= 1:
                out: list[R] = []
                for task in tasks:
                    try:
                        out.append(fn(task))
                    except Exception as e:
                        raise _task_error(desc, label(task), e) from e
                    bar.update(1)
                return out
            return _in_pool(fn, tasks, min(jobs, len(tasks)), bar, desc, label)
    finally:
        bar.close()


def _task_error(desc: str, name: str, cause: BaseException) -> TaskError:
    # Without ``desc``: the command that prints it says its own name first.
    return TaskError(f"task {name} failed: {type(cause).__name__}: {cause}", name, cause)


@contextlib.contextmanager
def _sigterm_raises() -> Iterator[None]:
    """While the block runs, SIGTERM raises ``Interrupted`` (once: a second one, during the
    clean-up, is ignored), so that the ``finally`` blocks that stop the workers run.

    Only in the main thread, and only over SIGTERM's default disposition: a handler the
    caller installed, or a SIGTERM the process was started ignoring, is left as it is (the
    workers still die with this process)."""
    if (
        threading.current_thread() is not threading.main_thread()
        or signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL
    ):
        yield
        return
    fired = False

    def handle(signum: int, frame: FrameType | None) -> None:
        nonlocal fired
        if not fired:
            fired = True
            raise Interrupted(signum)

    previous = signal.signal(signal.SIGTERM, handle)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


PR_SET_PDEATHSIG = 1  # <linux/prctl.h>


def _worker_init(parent: int) -> None:
    """What each pool worker runs first: SIGINT ignored (the parent decides what Ctrl-C
    stops), SIGTERM at its default (a worker forked from a parent in ``_sigterm_raises``
    would inherit its handler), and a watch on the parent (``_die_with_parent``)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    _die_with_parent(parent)


def _die_with_parent(parent: int) -> None:
    """End this process when its parent ends, however the parent ends (SIGKILL included).

    On Linux the kernel sends this process SIGKILL when its parent dies
    (``prctl(PR_SET_PDEATHSIG)``); on every system a daemon thread checks twice a second
    whether this process was reparented, and exits it then. A parent that died before the
    watch began (``parent`` no longer this process's parent, nor alive) ends it at once."""
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            import ctypes

            ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    ppid = os.getppid()
    if ppid != parent and not _alive(parent):
        os._exit(1)
    threading.Thread(target=_watch_parent, args=(ppid,), name="fanout-parent", daemon=True).start()


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, another user's
        return True
    return True


def _watch_parent(ppid: int) -> None:
    while os.getppid() == ppid:
        time.sleep(0.5)
    os._exit(1)  # reparented: the parent is gone, and nobody waits for this result


def _stop_workers(pool: ProcessPoolExecutor) -> None:
    """Terminate the pool's workers (SIGTERM), and kill those still alive after
    ``WORKER_STOP_S``: the running tasks are abandoned."""
    try:
        procs = list((getattr(pool, "_processes", None) or {}).values())
    except RuntimeError:  # changed while read; the kernel's watch still holds
        return
    for p in procs:
        with contextlib.suppress(Exception):
            p.terminate()
    deadline = time.monotonic() + WORKER_STOP_S
    for p in procs:
        with contextlib.suppress(Exception):
            p.join(max(0.0, deadline - time.monotonic()))
    for p in procs:
        with contextlib.suppress(Exception):
            if p.is_alive():
                p.kill()
                p.join(1.0)


def _check_picklable(
    fn: Callable[[T], R],
    tasks: Sequence[T],
    dumps: Callable[[Any], bytes],
    desc: str,
    label: Callable[[T], str],
) -> None:
    """``FanOutError`` naming the first of ``fn`` and the tasks that cannot be sent."""
    for what, obj in [(f"function {getattr(fn, '__qualname__', fn)!r}", fn)] + [
        (f"task {label(t)}", t) for t in tasks
    ]:
        try:
            dumps(obj)
        except Exception as e:
            raise FanOutError(
                f"{desc}: {what} cannot be sent to worker processes "
                f"({type(e).__name__}: {e}); use module-level functions and picklable values"
            ) from None


def _first_failure(
    failed: int, outcome: Callable[[int], BaseException | None], desc: str, names: Sequence[str]
) -> TaskError:
    """The error of the first task, in task order, that failed: ``failed`` or one before it.

    Called once every task before ``failed`` has finished, so that the task named is the
    one a run in one process would name, whatever order the workers finished in."""
    for k in range(failed + 1):
        exc = outcome(k)
        if exc is not None:
            return _task_error(desc, names[k], exc)
    raise AssertionError(f"task {failed} failed but has no exception")


def _in_pool(
    fn: Callable[[T], R],
    tasks: Sequence[T],
    workers: int,
    bar: Any,
    desc: str,
    label: Callable[[T], str],
) -> list[R]:
    results: list[Any] = [None] * len(tasks)
    pool = ProcessPoolExecutor(
        max_workers=workers, initializer=_worker_init, initargs=(os.getpid(),)
    )
    try:
        futures: list[Future[R]] = [pool.submit(fn, t) for t in tasks]
        index = {fut: k for k, fut in enumerate(futures)}
        pending = set(futures)
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for fut in sorted(done, key=index.__getitem__):
                k = index[fut]
                if fut.exception() is not None:
                    for later in futures[k + 1 :]:
                        later.cancel()  # those not started yet
                    wait(futures[:k])  # started before task k (the pool starts them in order)
                    names = [label(t) for t in tasks[: k + 1]]
                    err = _first_failure(k, lambda j: futures[j].exception(), desc, names)
                    raise err from err.cause
                results[k] = fut.result()
                bar.update(1)
    except BaseException as e:
        if not isinstance(e, Exception):  # SIGINT, SIGTERM, SystemExit: stop them now
            _stop_workers(pool)
        raise
    finally:
        # The tasks not started are dropped; those running finish (at most one per worker).
        pool.shutdown(cancel_futures=True)
    return results


def _apply(fn: Callable[[T], R], task: T) -> R:
    """``fn(task)``: what a Ray task runs."""
    return fn(task)


def _on_ray(
    fn: Callable[[T], R],
    tasks: Sequence[T],
    address: str,
    bar: Any,
    desc: str,
    label: Callable[[T], str],
) -> list[R]:
    ray = require_ray()
    from ray import cloudpickle

    _check_picklable(fn, tasks, cloudpickle.dumps, desc, label)
    started = connect_ray(address, log_to_driver=False)  # the workers' warnings stay there
    try:
        remote = ray.remote(num_cpus=1)(_apply)  # Ray takes Python functions only: any callable
        fn_ref = ray.put(fn)
        refs = [remote.remote(fn_ref, t) for t in tasks]
        index = {ref: k for k, ref in enumerate(refs)}
        results: list[Any] = [None] * len(tasks)

        def outcome(k: int) -> BaseException | None:
            """Task k's exception (Ray's wrapper taken off), or None; stores its result."""
            try:
                results[k] = ray.get(refs[k])
            except Exception as e:
                cause = getattr(e, "cause", None)
                if not isinstance(cause, BaseException):
                    return e
                if cause.__cause__ is None:  # the worker's traceback (RayTaskError's text)
                    cause.__cause__ = RemoteTraceback(str(e))
                return cause
            return None

        pending = list(refs)
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                k = index[ref]
                if outcome(k) is not None:
                    for later in refs[k + 1 :]:
                        ray.cancel(later)
                    names = [label(t) for t in tasks[: k + 1]]
                    err = _first_failure(k, outcome, desc, names)  # waits for those before k
                    raise err from err.cause
                bar.update(1)
        return results
    finally:
        if started:
            ray.shutdown()
