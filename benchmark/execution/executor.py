"""Where the runner's jobs execute: one small interface, and a local process pool behind it.

The runner hands an executor a function and a list of jobs and consumes the results as they finish; a
distributed engine (Ray, Dask, a batch queue) can take the pool's place by implementing `map_unordered`.
Job functions return their own failures as values (see benchmark.study.cell), so an executor only has to
report what the function could not: a crashed worker process.

Executors are chosen by name (`--executor local|serial|ray`, the EXECUTORS registry); a new engine is one
file with an `Executor` subclass and one entry point (group `ccil_bench.executors`). Jobs never assume a disk shared with the driver
or with other workers: a job writes its files under `scratch_dir()` (one directory per worker process)
and returns what it made by value.
"""

from __future__ import annotations

import atexit
import collections
import multiprocessing
import multiprocessing.connection
import os
import shutil
import signal
import socket
import tempfile
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

from tasks.errors import InputError
from tasks.plugins import Registry, is_subclass

Job = TypeVar("Job")
Result = TypeVar("Result")


def available_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


SCRATCH_ENV = "CCIL_BENCH_SCRATCH"
_SCRATCH: dict[tuple[int, str], Path] = {}  # (pid, root) -> that process's scratch directory


def scratch_dir() -> Path:
    """This worker process's own scratch directory (made on first use; never shared with another process).

    Under $CCIL_BENCH_SCRATCH if set (e.g. a node-local disk), else the system's temporary directory.
    Removed when the process exits normally (`remove_scratch`); a killed process cannot clean up, so
    the next process to make one on this host removes those of processes that no longer run."""
    pid, where = os.getpid(), os.environ.get(SCRATCH_ENV) or tempfile.gettempdir()
    key = (pid, where)
    if key not in _SCRATCH:
        root = Path(where)
        root.mkdir(parents=True, exist_ok=True)
        _remove_orphans(root)
        if not _SCRATCH:
            atexit.register(remove_scratch)
        _SCRATCH[key] = Path(tempfile.mkdtemp(prefix=f"{_scratch_prefix()}{pid}-", dir=root))
    return _SCRATCH[key]


def remove_scratch() -> None:
    """Remove this process's scratch directories (at exit; a worker's files were returned by value)."""
    for (pid, where), path in list(_SCRATCH.items()):
        if pid == os.getpid():
            shutil.rmtree(path, ignore_errors=True)
            del _SCRATCH[(pid, where)]


def _scratch_prefix() -> str:
    # the host in the name: a scratch root on a disk several nodes share never mistakes another node's
    # live process for a dead one of this host
    return f"ccil-bench-worker-{socket.gethostname()}-"


def _remove_orphans(root: Path) -> None:
    prefix = _scratch_prefix()
    for path in root.glob(prefix + "*"):
        pid = path.name[len(prefix):].split("-", 1)[0]
        if pid.isdigit() and not _running(int(pid)):
            shutil.rmtree(path, ignore_errors=True)


def _running(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    return True


@dataclass(frozen=True)
class LocalFile:
    """A driver's file handed to jobs on the same machine: the path itself (`share` of the local pool)."""

    path: Path

    def local_path(self) -> Path:
        return self.path


def files_under(root: Path) -> dict[str, bytes]:
    """Every file under `root`, by relative path: what a job returns instead of leaving files on its disk."""
    root = Path(root)
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def write_files(root: Path, files: dict[str, bytes]) -> list[Path]:
    """The driver's side of `files_under`: write them under `root` (each atomically: no half files)."""
    written = []
    for name, data in files.items():
        path = Path(root) / name
        path.parent.mkdir(parents=True, exist_ok=True)
        partial = path.with_name(f".{path.name}.{os.getpid()}.partial")
        partial.write_bytes(data)
        os.replace(partial, path)
        written.append(path)
    return written


class Executor(ABC):
    """Runs jobs as they are handed in: `submit(fn, job)` returns a handle, `wait_any()` blocks until a
    submitted job is done and returns `(its handle, its result or the exception that lost it)`. The runner's
    scheduler submits a job once what it depends on is done; `map_unordered` runs a fixed list."""

    workers: int

    @classmethod
    def create(cls, workers: int | None = None, address: str | None = None) -> Executor:
        """The executor for the command line's `--workers` and `--address` (only cluster engines take one)."""
        if address is not None:
            raise InputError(f"--address {address}: only --executor ray connects to a cluster")
        return cls(workers)

    @abstractmethod
    def submit(self, fn: Callable[[Job], Result], job: Job) -> Any: ...

    @abstractmethod
    def wait_any(self) -> tuple[Any, Result | BaseException]:
        """The next finished job (any order); only called while a submitted job is not returned yet."""

    def cancel_pending(self) -> None:  # noqa: B027 (optional)
        """Drop the jobs submitted and not returned (an interrupted run)."""

    def share(self, path: Path, extras: Sequence[Path] = ()) -> Any:
        """Make a driver's file (and `extras` beside it, e.g. its digest) readable by jobs: something with
        `local_path() -> Path` in the worker. On this machine, the path itself."""
        return LocalFile(Path(path))

    def map_unordered(self, fn: Callable[[Job], Result], jobs: Sequence[Job]
                      ) -> Iterator[tuple[int, Result | BaseException]]:
        """`(index of the job, result or the exception that lost it)` for every job, as they finish; at
        most `workers` in flight."""
        index: dict[Any, int] = {}
        queue = iter(enumerate(jobs))
        try:
            while True:
                while len(index) < self.workers and (item := next(queue, None)) is not None:
                    index[self.submit(fn, item[1])] = item[0]
                if not index:
                    return
                handle, result = self.wait_any()
                yield index.pop(handle), result
        finally:
            if index:
                self.cancel_pending()

    def close(self) -> None:  # noqa: B027 (optional for executors without resources)
        """Release workers (idempotent)."""

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


class SerialExecutor(Executor):
    """Every job in the driver's own process, one after the other, in order: for debugging (a breakpoint
    or a traceback lands in the job itself) and as the reference the other executors are tested against."""

    def __init__(self, workers: int | None = None):
        if workers not in (None, 1):
            raise InputError(f"--workers {workers}: the serial executor runs one job at a time (allowed: 1)")
        self.workers = 1
        self._queue: collections.deque[tuple[int, Callable[[Any], Any], Any]] = collections.deque()
        self._next = 0

    def submit(self, fn: Callable[[Job], Result], job: Job) -> int:
        self._next += 1
        self._queue.append((self._next, fn, job))
        return self._next

    def wait_any(self) -> tuple[int, Any]:
        handle, fn, job = self._queue.popleft()
        try:
            return handle, fn(job)
        except Exception as exc:  # as a pool reports it: this job's loss, not the run's
            return handle, exc

    def cancel_pending(self) -> None:
        self._queue.clear()


class WorkerLost(RuntimeError):
    """A worker process died while it ran a job (a crash, the OOM killer, a signal): that job's loss only."""


class LocalPool(Executor):
    """`workers` spawned processes on this machine, each pinned to its share of the cores.

    Each worker sets torch (and OpenMP/MKL) to `cores // workers` threads: the workers do not fight over
    the cores, and a cell's numbers do not depend on how many workers run beside it (the tests check
    1 vs 2 workers). Workers are spawned, not forked (torch and MuJoCo hold threads and GL state).

    Each worker has a pipe of its own and runs one job at a time, so a worker that dies loses only the job
    it held (`WorkerLost`); the others go on, and a fresh worker takes its place for the next job. Workers
    die with the parent in every window, start-up included (`_worker_main`), and ignore Ctrl-C: the parent
    decides, stopping them in `cancel_pending` and `close`.
    """

    def __init__(self, workers: int | None = None, cores: int | None = None):
        self.cores = cores or available_cores()
        self.workers = max(1, workers or self.cores)
        self.threads = max(1, self.cores // self.workers)
        self._idle: list[_Worker] = []
        self._busy: dict[_Worker, int] = {}  # worker -> handle of the job it runs
        self._queue: collections.deque[tuple[int, Callable[[Any], Any], Any]] = collections.deque()
        self._next = 0

    def submit(self, fn: Callable[[Job], Result], job: Job) -> int:
        self._next += 1
        self._queue.append((self._next, fn, job))
        self._dispatch()
        return self._next

    def _dispatch(self) -> None:
        """Hand queued jobs to idle workers, starting workers up to `workers` (from the caller's thread: the
        kernel's parent-death signal follows the thread that started a worker)."""
        while self._queue and (self._idle or len(self._busy) < self.workers):
            worker = self._idle.pop() if self._idle else _Worker(self.threads)
            handle, fn, job = self._queue.popleft()
            try:
                worker.conn.send((fn, job))
            except (OSError, ValueError):  # died while idle: retire it, the job goes to another worker
                worker.stop(kill=True)
                self._queue.appendleft((handle, fn, job))
                continue
            self._busy[worker] = handle

    def wait_any(self) -> tuple[int, Any]:
        while True:
            self._dispatch()
            by_conn = {w.conn: w for w in self._busy}
            by_sentinel = {w.process.sentinel: w for w in self._busy}
            for ready in multiprocessing.connection.wait([*by_conn, *by_sentinel]):
                worker = by_conn.get(ready) or by_sentinel.get(ready)
                if worker not in self._busy:
                    continue
                try:
                    got, result = (True, worker.conn.recv()) if worker.conn.poll() else (False, None)
                except (EOFError, OSError):  # the pipe closed: the worker died
                    got, result = False, None
                alive = worker.process.is_alive()
                if not got and alive:
                    continue
                handle = self._busy.pop(worker)
                if got and alive:
                    self._idle.append(worker)
                    return handle, result
                worker.stop(kill=True)
                if got:  # its result arrived, then it died
                    return handle, result
                return handle, WorkerLost(f"worker process {worker.process.pid} died ({worker.how_it_died()}) "
                                          "while running this job")

    def cancel_pending(self) -> None:
        """Drop queued jobs and stop the workers still running abandoned ones."""
        self._queue.clear()
        for worker in list(self._busy):
            worker.stop(kill=True)
        self._busy.clear()

    def close(self) -> None:
        self.cancel_pending()
        for worker in self._idle:
            worker.stop(kill=False)
        self._idle.clear()


class _Worker:
    """One spawned worker process and the parent's end of its pipe."""

    def __init__(self, threads: int):
        context = multiprocessing.get_context("spawn")
        self.conn, child = context.Pipe()
        # Not a daemon: a cell granted several cores evaluates its trials in processes of its own, which a
        # daemonic process may not start. The worker still dies with the runner (`die_with_parent`), and
        # `close` stops or kills every worker, so none is left for the interpreter's exit to wait on.
        self.process = context.Process(target=_worker_main, args=(child, threads, os.getpid()), daemon=False,
                                       name="ccil-bench-worker")
        self.process.start()
        child.close()

    def how_it_died(self) -> str:
        self.process.join(timeout=1)
        code = self.process.exitcode
        if code is None:
            return "no longer answering"
        return f"killed by signal {-code}" if code < 0 else f"exit code {code}"

    def stop(self, kill: bool) -> None:
        """Ask an idle worker to exit (or kill a busy one), and reap it."""
        if not kill:
            try:
                self.conn.send(None)
            except (OSError, ValueError):
                pass
            self.process.join(timeout=5)
        if self.process.is_alive():
            self.process.kill()
        self.process.join(timeout=5)
        self.conn.close()


def _worker_main(conn: Any, threads: int, parent_pid: int) -> None:
    """A worker's life: die with the parent, pin threads, then run jobs one at a time until told to stop."""
    die_with_parent(parent_pid)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the whole process group; the parent decides
    _init_worker(threads)
    try:
        _serve(conn)
    finally:  # multiprocessing's children skip atexit
        remove_scratch()


def _serve(conn: Any) -> None:
    while True:
        try:
            item = conn.recv()
        except (EOFError, OSError):  # the parent is gone
            return
        if item is None:
            return
        fn, job = item
        try:
            result = fn(job)
        except Exception as exc:  # the job's loss, reported as its result
            result = exc
        try:
            conn.send(result)
        except (OSError, ValueError):
            return
        except Exception as exc:  # the result could not be pickled
            conn.send(RuntimeError(f"the job's result could not be sent back: {type(exc).__name__}: {exc}"))


def _init_worker(threads: int) -> None:
    """Pin the thread pools before torch is imported."""
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[var] = str(threads)
    os.environ.setdefault("MUJOCO_GL", "osmesa")  # no display in workers; rendering is offscreen
    os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])
    import torch

    torch.set_num_threads(threads)
    torch.set_num_interop_threads(1)


def die_with_parent(parent_pid: int) -> None:
    """Linux: the kernel SIGKILLs this process when its parent dies (even by SIGKILL). A runner that died
    before this call (during the worker's start-up) is seen by the parent pid having changed."""
    try:
        import ctypes

        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        pr_set_pdeathsig = 1
        libc.prctl(pr_set_pdeathsig, signal.SIGKILL)
    except (OSError, AttributeError):
        pass
    if os.getppid() != parent_pid:
        os._exit(1)


# executor name -> its Executor class: the entry-point group `ccil_bench.executors` (tasks.plugins; one
# line per engine in a package's pyproject.toml; a module loads only when its engine is chosen)
EXECUTORS: Registry[type[Executor]] = Registry("executors", "executor", check=is_subclass(Executor))


def executor_names() -> list[str]:
    return list(EXECUTORS)


def make_executor(name: str, workers: int | None = None, address: str | None = None) -> Executor:
    """The executor registered as `name`, for `--workers` and `--address`."""
    if name not in EXECUTORS:
        raise InputError(f"--executor {name}: unknown (allowed: {', '.join(EXECUTORS)})")
    return EXECUTORS[name].create(workers, address)
