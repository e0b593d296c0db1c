"""A small process pool that knows which task each worker holds.

:class:`WorkerPool` hands each worker one task at a time over its own pipe, so a worker's
death costs exactly the task it held (:class:`WorkerDied`), a fresh worker takes its place
and the other tasks go on, where ``concurrent.futures.ProcessPoolExecutor`` breaks as a
whole. Workers ignore SIGINT and SIGTERM (:meth:`WorkerPool.close` kills them) and die with
the parent. Why and how: docs/design.md, section 'Worker processes'.
"""

from __future__ import annotations

import multiprocessing as mp
import multiprocessing.connection as mpc
import os
import signal
import sys
import traceback
from collections import deque
from collections.abc import Callable, Hashable, Iterator
from typing import Any

__all__ = ["WorkerDied", "TaskError", "WorkerPool", "release_memory", "usable_cpus"]


class WorkerDied(Exception):
    """The worker process holding a task exited before it answered."""

    def __init__(self, exitcode: int | None) -> None:
        self.exitcode = exitcode
        if exitcode is not None and exitcode < 0:
            try:
                how = f"killed by {signal.Signals(-exitcode).name}"
            except ValueError:
                how = f"killed by signal {-exitcode}"
        else:
            how = f"exit code {exitcode}"
        super().__init__(f"the worker process died ({how})")


class TaskError(Exception):
    """A task raised in its worker; ``traceback`` is the worker's formatted traceback."""

    def __init__(self, message: str, tb: str) -> None:
        super().__init__(message)
        self.traceback = tb


def usable_cpus() -> int:
    """The CPUs this process may run on (its affinity mask where the OS has one)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not on Linux
        return os.cpu_count() or 1


_TRIM: Any = None


def release_memory() -> None:
    """Hand freed heap memory back to the OS (glibc's ``malloc_trim``; elsewhere nothing).

    A long sweep frees each batch's arrays, but glibc keeps much of that heap mapped: without
    this, a process's RSS creeps up by megabytes per batch although nothing is held."""
    global _TRIM
    if _TRIM is None:
        _TRIM = False
        if sys.platform.startswith("linux"):
            try:
                import ctypes

                _TRIM = ctypes.CDLL(None).malloc_trim
            except (OSError, AttributeError):  # not glibc (e.g. musl)
                pass
    if _TRIM:
        _TRIM(0)


def _die_with_parent() -> None:
    if not sys.platform.startswith("linux"):
        return
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGKILL, 0, 0, 0)  # PR_SET_PDEATHSIG
    except Exception:  # pragma: no cover - best effort; EOF on the pipe still ends the worker
        pass


def _worker(conn: Any, parent_pid: int) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    _die_with_parent()
    if os.getppid() != parent_pid:  # the parent died before the line above
        return
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg is None:
            return
        fn, args, kwargs = msg
        try:
            reply: tuple[bool, Any] = (True, fn(*args, **kwargs))
        except BaseException as e:
            tb = "".join(traceback.format_exception(type(e), e, e.__traceback__))
            reply = (False, (f"{type(e).__name__}: {e}", tb))
        try:
            conn.send(reply)
        except (EOFError, OSError):
            return
        except Exception as e:  # the result does not pickle
            tb = "".join(traceback.format_exception(type(e), e, e.__traceback__))
            conn.send((False, (f"{type(e).__name__}: {e}", tb)))
        del reply
        release_memory()


class _Slot:
    def __init__(self, ctx: Any) -> None:
        self.conn, child = ctx.Pipe(duplex=True)
        self.proc = ctx.Process(target=_worker, args=(child, os.getpid()), daemon=True)
        self.proc.start()
        child.close()
        self.key: Hashable | None = None

    @property
    def busy(self) -> bool:
        return self.key is not None


class WorkerPool:
    """``processes`` worker processes running submitted calls, one at a time each.

    Use as a context manager (:meth:`close` kills whatever still runs)::

        with WorkerPool(2) as pool:
            pool.submit("a", fn, 1)
            for key, ok, value in pool.results():
                ...  # ok: value is fn's result; else a WorkerDied or TaskError

    :meth:`submit` may be called while iterating :meth:`results` (e.g. retries).
    """

    def __init__(self, processes: int, context: Any = None) -> None:
        if processes < 1:
            raise ValueError(f"processes: expected a positive number, got {processes}")
        self.processes = processes
        self._ctx = context or mp.get_context()
        self._slots: list[_Slot] = []
        self._queue: deque[tuple[Hashable, Callable[..., Any], tuple, dict]] = deque()

    def __enter__(self) -> WorkerPool:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close(kill=exc[0] is not None)

    def submit(self, key: Hashable, fn: Callable[..., Any], *args: Any, **kwargs: Any) -> None:
        """Queue ``fn(*args, **kwargs)`` (fn and arguments must pickle); ``key`` names it."""
        self._queue.append((key, fn, args, kwargs))

    def pids(self) -> list[int]:
        """Process ids of the live workers."""
        return [s.proc.pid for s in self._slots if s.proc.pid is not None and s.proc.is_alive()]

    def _dispatch(self) -> None:
        while self._queue:
            idle = next((s for s in self._slots if not s.busy), None)
            if idle is None:
                if len(self._slots) >= self.processes:
                    return
                idle = _Slot(self._ctx)
                self._slots.append(idle)
            key, fn, args, kwargs = self._queue.popleft()
            try:
                idle.conn.send((fn, args, kwargs))
            except (OSError, EOFError):  # died while idle: replace it, then try again
                self._drop(idle)
                self._queue.appendleft((key, fn, args, kwargs))
                continue
            idle.key = key

    def _drop(self, slot: _Slot) -> None:
        slot.conn.close()
        slot.proc.join(timeout=5)
        if slot.proc.is_alive():  # pragma: no cover - it closed its pipe but lingers
            slot.proc.kill()
            slot.proc.join(timeout=5)
        self._slots.remove(slot)

    def results(self) -> Iterator[tuple[Hashable, bool, Any]]:
        """``(key, ok, value)`` as tasks finish, until none is queued or running."""
        while True:
            self._dispatch()
            busy = [s for s in self._slots if s.busy]
            if not busy:
                return
            waitable: list[Any] = [s.conn for s in busy] + [s.proc.sentinel for s in busy]
            ready = set(mpc.wait(waitable))
            for slot in busy:
                if slot.conn not in ready and slot.proc.sentinel not in ready:
                    continue
                key, slot.key = slot.key, None
                reply: Any = None
                try:
                    if slot.conn.poll():
                        reply = slot.conn.recv()
                except (EOFError, OSError):
                    reply = None
                if reply is None:  # it died holding this task
                    slot.proc.join(timeout=5)
                    exitcode = slot.proc.exitcode
                    self._drop(slot)
                    yield key, False, WorkerDied(exitcode)
                    continue
                ok, value = reply
                yield key, ok, value if ok else TaskError(*value)

    def close(self, *, kill: bool = False) -> None:
        """Stop every worker: politely when ``kill`` is False and none is busy, else SIGKILL."""
        self._queue.clear()
        for slot in self._slots:
            if kill or slot.busy:
                slot.proc.kill()
            else:
                try:
                    slot.conn.send(None)
                except (OSError, EOFError):
                    pass
        for slot in self._slots:
            slot.proc.join(timeout=5)
            if slot.proc.is_alive():
                slot.proc.kill()
                slot.proc.join(timeout=5)
            slot.conn.close()
        self._slots.clear()
