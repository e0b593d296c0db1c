"""``--executor``: where a sweep's batches run besides this machine's processes.

- ``dask-local`` or ``dask-local:N``: a ``distributed.LocalCluster`` of N worker processes
  (default: the CPU count), bound to 127.0.0.1, started for the sweep and closed after it.
- ``tcp://HOST:PORT`` (or ``tls://``): a running Dask scheduler; its workers need fjr-mj
  installed (the same version) and see the batches as plain Python calls.

Each task is one batch of runs (:func:`fjr_mj.sweep.run_batch`), sent through the client's
``concurrent.futures`` face (``Client.get_executor``). Dask is an optional dependency:
``pip install "fjr-mj[dask]"``.
"""

from __future__ import annotations

import contextlib
import logging
import re
import signal
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

from fjr_mj.errors import FjrError
from fjr_mj.pool import usable_cpus

__all__ = ["ExecutorError", "DaskExecutor", "parse_executor", "open_executor"]

_LOCAL = re.compile(r"^dask-local(?::(\d+))?$")
_REMOTE = re.compile(r"^(tcp|tls)://[^\s/:]+:\d{1,5}$")
#: Seconds to wait for a scheduler to answer, or a local cluster to start.
CONNECT_TIMEOUT_S = 10


class ExecutorError(FjrError):
    """A bad ``--executor`` value, Dask missing, or a scheduler that does not answer."""


@dataclass(frozen=True)
class DaskExecutor:
    """A parsed ``--executor``: ``local_workers`` for ``dask-local[:N]``, else ``address``."""

    address: str | None = None
    local_workers: int | None = None

    @property
    def label(self) -> str:
        if self.address is not None:
            return f"the Dask scheduler at {self.address}"
        return f"a Dask LocalCluster of {self.local_workers} worker process(es)"


def parse_executor(text: str) -> DaskExecutor:
    """Parse ``dask-local``, ``dask-local:N`` or ``tcp://HOST:PORT``.

    Raises:
        ExecutorError: anything else.
    """
    m = _LOCAL.match(text)
    if m:
        n = int(m.group(1)) if m.group(1) else usable_cpus()
        if n < 1:
            raise ExecutorError(f"--executor {text}: expected at least 1 worker")
        return DaskExecutor(local_workers=n)
    if _REMOTE.match(text):
        return DaskExecutor(address=text)
    raise ExecutorError(
        f"--executor {text!r}: expected dask-local, dask-local:N or tcp://HOST:PORT"
    )


def _import_distributed() -> Any:
    try:
        import distributed
    except ImportError:
        raise ExecutorError(
            '--executor: Dask is not installed; install it with pip install "fjr-mj[dask]"'
        ) from None
    return distributed


@contextlib.contextmanager
def _sigint_ignored() -> Iterator[None]:
    """SIGINT ignored while the block runs (main thread only): the worker processes started
    then keep ignoring it, so that a Ctrl-C is handled by the sweep, which closes them."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


@contextlib.contextmanager
def open_executor(
    which: DaskExecutor, *, processes: bool = True
) -> Iterator[tuple[Any, int, int | None]]:
    """Connect (or start a local cluster); yield ``(executor, workers, threads_per_batch)``.

    ``workers`` is how many batches run at once (sizes the batches); ``threads_per_batch``
    is None on a remote cluster (each worker's own choice). Everything is closed on exit.

    Raises:
        ExecutorError: Dask missing, or the scheduler does not answer in time.
    """
    distributed = _import_distributed()
    cluster = None
    quiet = _Quiet()
    try:
        if which.local_workers is not None:
            n = which.local_workers
            with _sigint_ignored():  # inherited: Ctrl-C reaches this process alone
                cluster = distributed.LocalCluster(
                    n_workers=n,
                    threads_per_worker=1,
                    processes=processes,
                    host="127.0.0.1",
                    dashboard_address=None,
                    silence_logs=logging.ERROR,
                )
            address = cluster.scheduler_address
        else:
            address = which.address
        try:
            client = distributed.Client(address, timeout=CONNECT_TIMEOUT_S, set_as_default=False)
        except (OSError, TimeoutError) as e:
            raise ExecutorError(f"--executor {address}: no Dask scheduler answers ({e})") from None
        try:
            if cluster is not None:
                workers = which.local_workers or 1
                threads: int | None = max(1, usable_cpus() // workers)
            else:
                workers = max(1, sum(client.nthreads().values()))
                threads = None
            yield client.get_executor(pure=False), workers, threads
        finally:
            with contextlib.suppress(Exception):
                client.close(timeout=10)
    finally:
        if cluster is not None:
            with contextlib.suppress(Exception):
                cluster.close(timeout=10)
        quiet.restore()


class _Quiet:
    """Dask's and tornado's loggers held at CRITICAL: cancelling the pending batches of an
    interrupted sweep logs tracebacks of the cancellations themselves, and every failure
    that matters reaches the sweep's summary anyway."""

    NAMES = ("distributed", "tornado")

    def __init__(self) -> None:
        self._old = {n: logging.getLogger(n).level for n in self.NAMES}
        for n in self.NAMES:
            logging.getLogger(n).setLevel(logging.CRITICAL)

    def restore(self) -> None:
        for n, level in self._old.items():
            logging.getLogger(n).setLevel(level)
