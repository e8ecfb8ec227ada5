"""One writer per dataset root: an exclusive lock held for a writing job's whole lifetime.

Every job that writes a dataset (ingest, label, split, delete, merge, record, push, attach-audio) holds the
lock of its output root while it runs. The lock is the file ``.<root>.lock`` beside the root (the root itself
does not exist until the job renames it into place) and covers every sibling named after the root: the
staging folders ``.<root>.ingest`` / ``.<root>.label`` and the temporary roots ``.<root>.writing-<pid>``.

Use it as ``with dataset_lock(root, job="ingest"): ...``, or ``DatasetLock(root, job).acquire()`` /
``.release()`` for an object whose lifetime spans several calls, or decorate a job's function with
``@locks_output("label", lambda ds, out=None, **_: ...)``. The rules are in docs/locks_and_damaged_files.md.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import errno
import fcntl
import functools
import json
import os
import shutil
import socket
import sys
import threading
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass
from pathlib import Path

from vibeact.errors import DatasetBusyError

WRITING = "writing"  # purpose of the temporary root a dataset is built in (``.<root>.writing-<pid>``)


def _warn(message: str) -> None:
    """One ``warning:`` line on stderr: the job goes on, but the user should know what it cleaned up."""
    print(f"warning: {message}", file=sys.stderr, flush=True)


def lock_path(root: str | Path) -> Path:
    """The lock file of a dataset root: ``.<name>.lock`` beside it."""
    root = Path(root)
    return root.with_name(f".{root.name}.lock")


def sibling(root: str | Path, purpose: str, pid: int | None = None) -> Path:
    """A hidden sibling of ``root`` named after it: ``.<name>.<purpose>-<pid>`` (this process by default)."""
    root = Path(root)
    return root.with_name(f".{root.name}.{purpose}-{os.getpid() if pid is None else pid}")


def _proc_start(pid: int) -> int | None:
    """Start time of a process in clock ticks since boot (Linux), to tell a reused pid from its first owner."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return int(stat.rsplit(")", 1)[1].split()[19])


@dataclass(frozen=True)
class LockHolder:
    """Who holds a lock (the lock file's contents)."""

    pid: int
    host: str
    job: str
    started: str  # ISO 8601, UTC
    proc_start: int | None = None

    def describe(self) -> str:
        return f"{self.job} (pid {self.pid} on host {self.host}, started {self.started})"

    def alive(self) -> bool:
        """Whether the holding process still runs; only answerable on its own host (else assumed alive)."""
        if self.host != socket.gethostname():
            return True
        try:
            os.kill(self.pid, 0)
        except ProcessLookupError:
            return False
        except PermissionError:
            pass
        now = _proc_start(self.pid)
        return self.proc_start is None or now is None or now == self.proc_start

    @classmethod
    def here(cls, job: str) -> LockHolder:
        return cls(pid=os.getpid(), host=socket.gethostname(), job=job,
                   started=_dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
                   proc_start=_proc_start(os.getpid()))


def _read_holder(fd: int) -> LockHolder | None:
    try:
        raw = json.loads(os.pread(fd, 4096, 0) or b"null")
        return LockHolder(**raw) if isinstance(raw, dict) else None
    except (OSError, ValueError, TypeError):
        return None


def current_holder(root: str | Path) -> LockHolder | None:
    """The live holder of ``root``'s lock as its lock file names it, or None (for messages; takes nothing)."""
    try:
        fd = os.open(lock_path(root), os.O_RDONLY)
    except OSError:
        return None
    try:
        holder = _read_holder(fd)
    finally:
        os.close(fd)
    return holder if holder is not None and holder.alive() else None


# Locks this process holds: lock path -> [fd, depth, pid]. A job that calls another locking function on the
# same root (ingest → write_dataset) re-enters instead of refusing itself; a forked child does not inherit it.
_HELD: dict[str, list[int]] = {}
_HELD_GUARD = threading.Lock()


class DatasetLock:
    """The exclusive lock of one dataset root (re-entrant within a process)."""

    def __init__(self, root: str | Path, job: str) -> None:
        self.root = Path(root)
        self.job = job
        self.path = lock_path(self.root)
        self._key = str(self.path.absolute())
        self._held = False

    def acquire(self) -> DatasetLock:
        """Take the lock, or raise :class:`DatasetBusyError` at once naming the holder."""
        with _HELD_GUARD:
            held = _HELD.get(self._key)
            if held is not None and held[2] == os.getpid():
                held[1] += 1
                self._held = True
                return self
            self.path.parent.mkdir(parents=True, exist_ok=True)
            fd = self._take()
            _HELD[self._key] = [fd, 1, os.getpid()]
            self._held = True
        _remove_orphans(self.root)
        return self

    def _take(self) -> int:
        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                except BlockingIOError:
                    self._refuse(_read_holder(fd))
                except OSError as exc:  # a filesystem without flock: the holder's pid decides alone
                    if exc.errno not in (errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOSYS):
                        raise
                # The last holder unlinks the file before unlocking it: a file locked after that is not the lock.
                try:
                    if os.fstat(fd).st_ino != os.stat(self.path).st_ino:
                        continue
                except FileNotFoundError:
                    continue
                previous = _read_holder(fd)
                if previous is not None:
                    if previous.alive():
                        self._refuse(previous)
                    _warn(f"{self.path}: took over the stale lock of {self.root} left by {previous.describe()}; "
                          "that process is gone")
                mine = json.dumps(asdict(LockHolder.here(self.job))).encode()
                os.ftruncate(fd, 0)
                os.pwrite(fd, mine, 0)
                fd, taken = -1, fd
                return taken
            finally:
                if fd >= 0:
                    os.close(fd)

    def _refuse(self, holder: LockHolder | None) -> None:
        who = holder.describe() if holder is not None else "another process (holder unknown)"
        hint = "wait for it to finish"
        if holder is not None and holder.host != socket.gethostname():
            hint += f", or delete {self.path} if that job is gone (its host's processes cannot be checked here)"
        raise DatasetBusyError(f"dataset root is locked by {who}; {hint}", file=self.root, holder=holder)

    def release(self) -> None:
        """Give the lock back (the file is removed when the outermost holder in this process releases)."""
        if not self._held:
            return
        self._held = False
        with _HELD_GUARD:
            held = _HELD.get(self._key)
            if held is None or held[2] != os.getpid():
                return
            held[1] -= 1
            if held[1] > 0:
                return
            del _HELD[self._key]
            with contextlib.suppress(FileNotFoundError):
                self.path.unlink()
            os.close(held[0])

    def __enter__(self) -> DatasetLock:
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


def dataset_lock(root: str | Path, job: str) -> DatasetLock:
    """``with dataset_lock(root, job="ingest"):`` holds the exclusive lock of ``root`` for the block."""
    return DatasetLock(root, job)


def locks_output(job: str, root_of: Callable[..., str | Path]) -> Callable:
    """Decorator: the function runs holding the lock of ``root_of(*args, **kwargs)`` (its output root)."""

    def decorate(fn: Callable) -> Callable:
        @functools.wraps(fn)
        def locked(*args, **kwargs):
            with dataset_lock(root_of(*args, **kwargs), job=job):
                return fn(*args, **kwargs)

        return locked

    return decorate


def _pid_of(path: Path, prefix: str) -> int | None:
    tail = path.name[len(prefix):]
    return int(tail) if tail.isdigit() else None


def _remove_orphans(root: Path) -> None:
    """Remove the temporary roots of interrupted runs (``.<root>.writing-<pid>`` of other processes).

    Called with the lock just taken: no other process writes under this root's names now, so every such
    folder not of this process is left over from a run that was killed.
    """
    prefix = f".{root.name}.{WRITING}-"
    for path in sorted(root.parent.glob(f"{_glob_escape(prefix)}*")):
        pid = _pid_of(path, prefix)
        if pid is None or pid == os.getpid() or not path.is_dir():
            continue
        size = sum(f.stat().st_size for f in path.rglob("*") if f.is_file())
        shutil.rmtree(path, ignore_errors=True)
        _warn(f"{path}: removed the temporary root of an interrupted run (pid {pid}, {size / 1e6:.1f} MB)")


def _glob_escape(text: str) -> str:
    """``text`` with glob metacharacters quoted."""
    return "".join(f"[{c}]" if c in "*?[" else c for c in text)


@contextlib.contextmanager
def dataset_locks(roots: list[Path], job: str) -> Iterator[None]:
    """Hold the locks of several roots at once (a split writes one dataset per split)."""
    with contextlib.ExitStack() as stack:
        for root in roots:
            stack.enter_context(dataset_lock(root, job))
        yield
