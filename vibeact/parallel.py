"""Where episode and session tasks run: in this process, in local worker processes, or as Ray tasks.

The data jobs (``vibeact label``, ``synth``, ``ingest``) describe their work as independent tasks, one
function applied to one episode or session, and hand them to :func:`run_tasks` with a :class:`Where`. The
same task function runs in every backend, so the backends give the same results value for value. Results
come back to the driver (this process) as they finish, which is where the jobs stage them, so resuming
works the same whatever ran the tasks. A failing task does not stop the others; when all are done the
failure is raised naming its task (a :class:`~vibeact.errors.VibeactDataError`, which already locates
itself, is raised as it is).
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing
import uuid
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import Any

from tqdm import tqdm

from vibeact.errors import VibeactDataError

#: addresses ``--ray`` accepts besides ``HOST:PORT``: ``auto`` joins the cluster this machine belongs to
#: (``ray start``), ``local`` starts a private Ray instance on this machine's cores
LOCAL = "local"


class ParallelError(VibeactDataError):
    """Work that could not be run or finished where it was sent."""


class TaskFailedError(ParallelError):
    """One or more tasks failed; ``failures`` holds ``(task name, exception)``. The other tasks' results
    were delivered (and staged by the job), so running the job again resumes."""

    def __init__(self, failures: list[tuple[str, BaseException]], total: int) -> None:
        self.failures = failures
        first, exc = failures[0]
        more = f" (and {len(failures) - 1} more: {', '.join(n for n, _ in failures[1:])})" if len(failures) > 1 else ""
        super().__init__(f"{first}: {type(exc).__name__}: {exc}{more}; {total - len(failures)} of {total} tasks "
                         f"finished and were kept, run again to resume")


@dataclass(frozen=True)
class Where:
    """Where tasks run: ``ray`` (an address, see :data:`LOCAL`) wins over ``workers`` local processes;
    ``workers <= 1`` without ``ray`` runs them one after another in this process."""

    workers: int = 1
    ray: str | None = None
    #: CPUs a Ray task reserves
    cpus_per_task: float = 1.0

    def describe(self) -> str:
        if self.ray:
            return f"ray ({self.ray})"
        return f"{self.workers} worker processes" if self.workers > 1 else "this process"


def init_ray(address: str) -> Any:
    """Connect to the Ray cluster at ``address`` (``auto``, ``HOST:PORT``, or :data:`LOCAL`) unless this
    process already is; returns the ``ray`` module."""
    try:
        import ray
    except ImportError as exc:
        raise ParallelError("Ray is not installed", field="--ray",
                            expected="pip install 'vibeact[cluster]'") from exc
    if not ray.is_initialized():
        try:
            ray.init(address=None if address == LOCAL else address, include_dashboard=False,
                     log_to_driver=False, configure_logging=False)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            raise ParallelError(f"cannot reach a Ray cluster at {address!r}: {exc}", field="--ray",
                                expected="'auto' on a node of a running cluster (ray start --head), HOST:PORT, "
                                         f"or {LOCAL!r}") from exc
    return ray


# ── worker side ────────────────────────────────────────────────────────────────────────────────────

_SETUP_KEY: list[str | None] = [None]


def _call(key: str, setup: Callable[..., None] | None, setup_args: tuple, fn: Callable[..., Any], args: tuple) -> Any:
    """Run ``fn(*args)`` after ``setup(*setup_args)``, which runs once per process and job (``key``)."""
    if setup is not None and _SETUP_KEY[0] != key:
        setup(*setup_args)
        _SETUP_KEY[0] = key
    return fn(*args)


# ── driver side ────────────────────────────────────────────────────────────────────────────────────


def run_tasks(
    fn: Callable[..., Any],
    tasks: Iterable[tuple[str, tuple]],
    *,
    where: Where,
    total: int,
    on_result: Callable[[str, Any], None],
    setup: Callable[..., None] | None = None,
    setup_args: tuple = (),
    desc: str = "tasks",
    unit: str = "task",
    progress: bool = True,
) -> None:
    """Apply ``fn`` to every ``(name, args)`` of ``tasks`` where ``where`` says; ``on_result(name, result)``
    runs here, in completion order. ``tasks`` is read lazily, a few more than can run at once, so a
    generator that loads each task's arrays keeps only those in memory. ``setup(*setup_args)`` prepares
    each worker process once (e.g. builds a scene). Module-level functions only: they travel by name."""
    key = uuid.uuid4().hex
    failures: list[tuple[str, BaseException]] = []
    bar = tqdm(total=total, desc=desc, unit=unit, disable=not progress)

    def deliver(name: str, get: Callable[[], Any]) -> None:
        try:
            result = get()
        except Exception as exc:  # noqa: BLE001  (kept, named and raised after the others finished)
            failures.append((name, getattr(exc, "cause", None) or exc))  # a RayTaskError wraps the task's own
        else:
            on_result(name, result)
        bar.update()

    try:
        if where.ray:
            _run_ray(where, key, fn, tasks, setup, setup_args, deliver)
        elif where.workers > 1:
            _run_pool(where.workers, key, fn, tasks, setup, setup_args, deliver)
        else:
            for name, args in tasks:
                deliver(name, lambda args=args: _call(key, setup, setup_args, fn, args))
    finally:
        bar.close()
    if not failures:
        return
    if len(failures) == 1 and isinstance(failures[0][1], VibeactDataError):
        raise failures[0][1]
    raise TaskFailedError(failures, total) from failures[0][1]


def _window(tasks: Iterable[tuple[str, tuple]], size: int, submit: Callable[[tuple], Any],
            wait: Callable[[list], Iterable[Any]], running: dict[Any, str]) -> Iterator[tuple[str, Any]]:
    """Keep up to ``size`` tasks submitted (their handles in ``running``); yield ``(name, handle)`` of each
    as ``wait`` reports it done."""
    it = iter(tasks)
    for name, args in it:
        running[submit(args)] = name
        if len(running) >= size:
            break
    while running:
        for handle in wait(list(running)):
            yield running.pop(handle), handle
            for name, args in it:
                running[submit(args)] = name
                break


def _run_pool(workers: int, key: str, fn, tasks, setup, setup_args, deliver) -> None:
    ctx = multiprocessing.get_context("spawn")  # no inherited MuJoCo / torch state in the workers
    with cf.ProcessPoolExecutor(workers, mp_context=ctx) as pool:
        try:
            for name, fut in _window(tasks, 2 * workers, lambda a: pool.submit(_call, key, setup, setup_args, fn, a),
                                     lambda fs: cf.wait(fs, return_when=cf.FIRST_COMPLETED).done, {}):
                deliver(name, fut.result)
        except BaseException:
            pool.shutdown(wait=True, cancel_futures=True)
            raise


def _run_ray(where: Where, key: str, fn, tasks, setup, setup_args, deliver) -> None:
    ray = init_ray(where.ray)
    remote = ray.remote(num_cpus=where.cpus_per_task, max_retries=0)(_call)
    setup_ref = ray.put(setup_args)  # once per job, not once per task
    slots = max(1, int(ray.cluster_resources().get("CPU", 1) // where.cpus_per_task))
    running: dict = {}
    try:
        # each task's arrays go through the object store (zero-copy for numpy), not the call's arguments
        for name, ref in _window(tasks, 2 * slots, lambda a: remote.remote(key, setup, setup_ref, fn, ray.put(a)),
                                 lambda refs: ray.wait(refs, num_returns=1)[0], running):
            deliver(name, lambda ref=ref: ray.get(ref))
    except BaseException:
        for ref in running:
            ray.cancel(ref, force=True)
        raise
