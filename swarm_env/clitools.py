"""What every ``swarm-env`` command shares: one-line errors, argument types, output folders.

The rules, the same for ``run``, ``reproduce``, ``sweep``, ``bench``, ``train``, ``leaderboard`` and
``evaluate``:

- **A bad input is one line and exit status 2.** A command raises ``CommandError`` (or its
  parser rejects an argument); ``swarm_env.cli.main`` prints ``swarm-env CMD: message`` on
  stderr and returns 2. No traceback, and nothing half-written: inputs and output folders
  are checked before any work starts, and a folder is created only when there is something
  to put in it.
- **An output folder is never overwritten silently.** ``output_dir`` returns the folder
  asked for if it does not exist or is empty; if it holds files, the next free
  ``NAME_2``, ``NAME_3`` ... beside it (the command prints where it wrote), unless the user
  passed ``--overwrite``, which writes into the folder as it is.
- **A folder chosen is claimed at once**, so that two commands started together never
  choose the same one (the check and the choice are one step). A claim is an exclusive
  lock (``fcntl.flock``) held by the process until it ends, on a lock file named after the
  folder's absolute path in ``claims_dir()`` (the temp folder; nothing is written beside
  the output, and a failed command leaves nothing behind). A folder claimed by another live
  process is not free, even while it is still empty or absent: the second command takes
  ``NAME_2``; with ``--overwrite`` it is refused. A process passes the folders it claimed
  for a child (``swarm-env train --seeds --jobs``) in ``SWARM_ENV_CLAIMS``
  (``claims_env``). Locks are per machine (not across NFS clients) and per user; on a
  system without ``fcntl`` the claim is only the check.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import os
import tempfile
import threading
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import NoReturn, TypeVar

from swarm_env.params import FAILED_ROBOTS

T = TypeVar("T")


class CommandError(Exception):
    """A user's mistake in a command's input; the message is one line naming the input."""


class Parser(argparse.ArgumentParser):
    """``argparse.ArgumentParser`` whose errors are one line (``prog: message``), exit 2."""

    def error(self, message: str) -> NoReturn:
        """Print ``prog: message (see --help)`` on stderr and exit with status 2."""
        self.exit(2, f"{self.prog}: {message} (see --help)\n")


def add_output_arguments(parser: argparse.ArgumentParser, default: str) -> None:
    """``--out`` (a folder; ``default`` says what it is when not given) and ``--overwrite``,
    worded the same for every command that writes a folder (see ``output_dir``)."""
    parser.add_argument(
        "--out",
        type=Path,
        default=None,
        help=f"output folder (default {default}); if it holds files, the next free "
        "NAME_2, NAME_3 ... beside it, unless --overwrite",
    )
    parser.add_argument(
        "--overwrite", action="store_true", help="write into --out even if it holds files"
    )


def _number(text: str, kind: type, what: str, ok: object) -> int | float:
    try:
        value = kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not {what}") from None
    if kind is float and not (value == value and abs(value) != float("inf")):
        raise argparse.ArgumentTypeError(f"{text!r} is not {what}")
    if not ok(value):  # type: ignore[operator]
        raise argparse.ArgumentTypeError(f"{text!r} is not {what}")
    return value


def nonnegative_int(text: str) -> int:
    """An argparse type: an int >= 0."""
    return int(_number(text, int, "an int >= 0", lambda v: v >= 0))


def positive_int(text: str) -> int:
    """An argparse type: an int >= 1."""
    return int(_number(text, int, "an int >= 1", lambda v: v >= 1))


def positive_float(text: str) -> float:
    """An argparse type: a finite number > 0."""
    return float(_number(text, float, "a finite number > 0", lambda v: v > 0))


def _nearest_existing(path: Path) -> Path:
    p = path.absolute()
    while not p.exists():
        p = p.parent
    return p


def check_writable(path: Path, what: str = "--out") -> None:
    """Raise ``CommandError`` unless a folder could be created (or written) at ``path``.

    Probes by writing a temporary file in the nearest existing folder, then removes it, so
    a read-only file system is found too (permission bits alone do not stop root).
    """
    if path.exists() and not path.is_dir():
        raise CommandError(f"{what} {path}: exists and is not a folder")
    base = _nearest_existing(path)
    if not base.is_dir():
        raise CommandError(f"{what} {path}: {base} is a file, so no folder can be made there")
    try:
        fd, probe = tempfile.mkstemp(dir=base, prefix=".swarm-env-probe-")
    except OSError as e:
        raise CommandError(f"{what} {path}: not writable ({e.strerror})") from None
    os.close(fd)
    os.unlink(probe)


CLAIMS_ENV = "SWARM_ENV_CLAIMS"
"""The environment variable through which a parent passes a child the folders it claimed
for it (``claims_env``): their claim keys, separated by ``os.pathsep``."""


@dataclass
class _Claim:
    fd: int
    lock: Path
    path: Path
    hold: bool  # kept until the process ends, even once the folder holds files


_HELD: dict[str, _Claim] = {}  # claim key -> this process's lock
_CLAIMING = threading.Lock()  # one claim at a time in this process


def claims_dir() -> Path:
    """Where the lock files of output folders are: ``<temp>/swarm-env-claims-<uid>``."""
    uid = os.getuid() if hasattr(os, "getuid") else 0
    return Path(tempfile.gettempdir()) / f"swarm-env-claims-{uid}"


def claim_key(path: Path) -> str:
    """The name of ``path``'s claim: a digest of its absolute, resolved path."""
    return hashlib.sha256(str(Path(os.path.abspath(path)).resolve()).encode()).hexdigest()[:40]


def claims_env(paths: Iterable[Path]) -> dict[str, str]:
    """The environment entry that hands a child process this process's claims on ``paths``
    (the child then treats them as its own; the parent keeps the locks while it waits)."""
    return {CLAIMS_ENV: os.pathsep.join(claim_key(p) for p in paths)}


def _inherited() -> set[str]:
    return {k for k in os.environ.get(CLAIMS_ENV, "").split(os.pathsep) if k}


def _lock(key: str) -> tuple[int, Path] | None:
    """An exclusive lock on ``key``'s lock file: ``(fd, file)``, or None if another process
    holds it. ``(-1, file)`` where no lock can be taken (no ``fcntl``, no temp folder)."""
    try:
        import fcntl
    except ImportError:  # not POSIX: the claim is only the check
        return -1, Path()
    folder = claims_dir()
    lock = folder / f"{key}.lock"
    for _ in range(100):
        try:
            folder.mkdir(mode=0o700, parents=True, exist_ok=True)
            fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o600)
        except OSError:
            return -1, lock
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            return None
        try:  # the file may have been removed (released) between open and flock
            same = os.stat(lock).st_ino == os.fstat(fd).st_ino
        except OSError:
            same = False
        if same:
            return fd, lock
        os.close(fd)
    return -1, lock


def _unlock(fd: int, lock: Path, remove: bool) -> None:
    if fd < 0:
        return
    if remove:  # only once the folder holds files: a later claimer sees it taken anyway
        with contextlib.suppress(OSError):
            os.unlink(lock)
    os.close(fd)


def _holds_files(path: Path) -> bool:
    try:
        return path.is_dir() and any(path.iterdir())
    except OSError:
        return False


def _release_filled() -> None:
    """Drop this process's claims on folders that now hold files (a file is a claim)."""
    for key, c in list(_HELD.items()):
        if not c.hold and _holds_files(c.path):
            del _HELD[key]
            _unlock(c.fd, c.lock, remove=True)


def _claim(path: Path, free: Callable[[Path], bool], hold: bool) -> bool | None:
    """Claim ``path`` if ``free(path)``: True if claimed (or this process, or its parent,
    holds it already), False if it is not free, None if another process holds it."""
    key = claim_key(path)
    if key in _HELD:
        _HELD[key].hold |= hold
        return free(path)
    got = _lock(key)
    if got is None:
        return free(path) if key in _inherited() else None
    fd, lock = got
    if not free(path):
        _unlock(fd, lock, remove=_holds_files(path))
        return False
    _HELD[key] = _Claim(fd, lock, path, hold)
    return True


def _empty_or_absent(path: Path) -> bool:
    return not path.exists() or (path.is_dir() and not any(path.iterdir()))


def claim(path: Path, what: str = "--out", free: Callable[[Path], bool] | None = None) -> None:
    """Claim ``path`` for this process until it ends, whatever it holds (a folder written in
    place: ``--overwrite``, a resumed run); ``CommandError`` if another process holds it."""
    with _CLAIMING:
        if _claim(path, free or (lambda p: True), hold=True) is None:
            raise CommandError(
                f"{what} {path}: another swarm-env command is writing it now "
                "(wait for it to end, or choose another folder)"
            )


def claim_if_free(path: Path, free: Callable[[Path], bool]) -> bool:
    """Claim ``path`` (a folder or a file name) for this process if ``free(path)`` and no
    other process holds it; whether it did. For outputs that are not one folder (the file
    pair of ``swarm-env sweep --out``)."""
    with _CLAIMING:
        _release_filled()
        return bool(_claim(path, free, hold=False))


def output_dir(
    path: Path, *, overwrite: bool = False, what: str = "--out", hold: bool = False
) -> Path:
    """The folder a command should write: ``path``, or the next free ``path_K``, claimed.

    See the module docstring for the rule. Checks that the folder can be written and claims
    it (free = absent or empty, and not claimed by another process); creates nothing: the
    caller makes it (``mkdir(parents=True, exist_ok=True)``) once its inputs are validated.
    ``--overwrite`` claims ``path`` as it is, and is refused if another process holds it.
    A claim is released when the process ends, or (unless ``hold``) at this process's next
    ``output_dir`` once the folder holds files.
    """
    check_writable(path, what)
    with _CLAIMING:
        _release_filled()
    if overwrite:
        claim(path, what)
        return path
    with _CLAIMING:
        if _claim(path, _empty_or_absent, hold):
            return path
        # ".", ".." and "a/.." have no name of their own: the _K goes beside the folder meant.
        normal = Path(os.path.normpath(path))
        base = normal.resolve() if normal.name in ("", ".", "..") else normal
        k = 2
        while True:
            candidate = base.with_name(f"{base.name}_{k}")
            if _claim(candidate, _empty_or_absent, hold):
                break
            k += 1
    try:
        check_writable(candidate, what)
    except CommandError:
        release(candidate)
        raise
    return candidate


def release(path: Path) -> None:
    """Give up this process's claim on ``path`` (if it holds one)."""
    with _CLAIMING:
        c = _HELD.pop(claim_key(path), None)
        if c is not None:
            _unlock(c.fd, c.lock, remove=_holds_files(c.path))


def distinct(values: Iterable[T], option: str) -> list[T]:
    """``values`` as a list; ``CommandError`` if one is given twice (it would be run twice
    and weigh twice in a mean over seeds)."""
    seen: list[T] = []
    for v in values:
        if v in seen:
            raise CommandError(f"{option}: {v} given twice")
        seen.append(v)
    return seen


def check_targets(
    folder: Path, files: Sequence[str], folders: Sequence[str] = (), what: str = "--out"
) -> None:
    """``CommandError`` unless the ``files`` and ``folders`` a command will write inside
    ``folder`` can be written: an existing one must be of its kind (a file where a file
    goes) and a file must open for writing. Matters with ``--overwrite``, which writes into
    a folder as it is."""
    for name in files:
        path = folder / name
        if path.is_dir():
            raise CommandError(f"{what} {folder}: {path} is a folder, where a file goes")
        if path.exists():
            try:
                with path.open("ab"):  # opens for writing, changes nothing
                    pass
            except OSError as e:
                reason = f"{path} is not writable ({e.strerror})"
                raise CommandError(f"{what} {folder}: {reason}") from None
    for name in folders:
        path = folder / name
        if path.exists() and not path.is_dir():
            raise CommandError(f"{what} {folder}: {path} is a file, where a folder goes")


ROBUSTNESS_OPTIONS = (
    "obs_noise",
    "action_noise",
    "sensing_radius_spread",
    "failure_rate",
    "failed_robots",
)
"""The env's robustness keywords (``FlockingParams``) that ``add_robustness_arguments``
exposes as ``--obs-noise`` ... ``--failed-robots``."""


def add_robustness_arguments(parser: argparse.ArgumentParser) -> None:
    """``--obs-noise``, ``--action-noise``, ``--sensing-radius-spread``, ``--failure-rate``
    and ``--failed-robots``, worded the same for every command that runs episodes; each is
    left to the env's default (off) unless given, and checked by ``FlockingParams``."""
    group = parser.add_argument_group("robustness (docs/environment.md; off by default)")
    group.add_argument(
        "--obs-noise",
        type=float,
        nargs="+",
        default=None,
        metavar="SIGMA",
        help="noise on sensing: one σ for range (relative) and bearing (rad), or two",
    )
    group.add_argument(
        "--action-noise", type=float, default=None, help="σ added to each action component"
    )
    group.add_argument(
        "--sensing-radius-spread", type=float, default=None, help="s: SB_i in SB·[1 − s, 1 + s]"
    )
    group.add_argument(
        "--failure-rate", type=float, default=None, help="probability per robot per step"
    )
    group.add_argument(
        "--failed-robots", default=None, choices=FAILED_ROBOTS, help="what a failed robot becomes"
    )


def robustness_kwargs(args: argparse.Namespace) -> dict[str, object]:
    """The robustness keywords given on the command line (``add_robustness_arguments``), as
    env keywords; ``CommandError`` for three or more ``--obs-noise`` values."""
    out: dict[str, object] = {}
    for name in ROBUSTNESS_OPTIONS:
        value = getattr(args, name, None)
        if value is None:
            continue
        if name == "obs_noise":
            if len(value) > 2:
                raise CommandError(f"--obs-noise takes one or two values, got {len(value)}")
            value = value[0] if len(value) == 1 else (value[0], value[1])
        out[name] = value
    return out
