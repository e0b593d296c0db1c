"""``--executor``: where a sweep's batches run besides this machine's processes.

- ``dask-local`` or ``dask-local:N``: a ``distributed.LocalCluster`` of N worker processes
  (default: the CPU count; at most :func:`max_local_workers`), bound to 127.0.0.1, started
  for the sweep and closed after it; over TLS with certificates made for it when
  ``cryptography`` is installed (the ``dask`` extra brings it), so that other users of the
  machine cannot submit work to it.
- ``tls://HOST:PORT``: a running Dask scheduler, over mutually authenticated TLS: the
  ``--tls-ca-file``, ``--tls-cert`` and ``--tls-key`` files (PEM), or Dask's own
  configuration (``distributed.comm.tls.ca-file``, ``distributed.comm.tls.client.cert``,
  ``distributed.comm.tls.client.key``).
- ``tcp://HOST:PORT``: a running scheduler over plain TCP: unauthenticated and unencrypted,
  so anyone who can reach it can run code on its workers and send back results that this
  process unpickles; :attr:`DaskExecutor.warning` says so for any host but loopback.

The workers need fjr-mj installed (the same version) and see the batches as plain Python
calls. Each task is one batch of runs (:func:`fjr_mj.sweep.run_batch`), sent through the
client's ``concurrent.futures`` face (``Client.get_executor``). Dask is an optional
dependency: ``pip install "fjr-mj[dask]"``.
"""

from __future__ import annotations

import contextlib
import ipaddress
import logging
import os
import re
import signal
import threading
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

from fjr_mj.errors import FjrError
from fjr_mj.pool import usable_cpus

__all__ = [
    "ExecutorError",
    "DaskExecutor",
    "parse_executor",
    "open_executor",
    "max_local_workers",
    "LOCAL_WORKERS_PER_CPU",
]

_LOCAL = re.compile(r"^dask-local(?::(\d+))?$")
# tcp:// or tls://, a host name or IPv4 address (no ':' or '/') or a bracketed IPv6, a port
_REMOTE = re.compile(r"^(tcp|tls)://([^\s/:\[\]]+|\[[0-9A-Fa-f:.]+\]):(\d{1,5})$")
#: Seconds to wait for a scheduler to answer, or a local cluster to start.
CONNECT_TIMEOUT_S = 10
#: ``dask-local:N`` takes at most this many worker processes per usable CPU (and at least
#: :data:`LOCAL_WORKERS_FLOOR` in all): each is a Python process holding MuJoCo and Dask
#: (a few hundred MB), and beyond one per CPU they only share the same cores.
LOCAL_WORKERS_PER_CPU = 4
LOCAL_WORKERS_FLOOR = 8


def max_local_workers(cpus: int | None = None) -> int:
    """The most worker processes ``dask-local:N`` starts: :data:`LOCAL_WORKERS_PER_CPU` per
    usable CPU, and at least :data:`LOCAL_WORKERS_FLOOR`."""
    n = usable_cpus() if cpus is None else cpus
    return max(LOCAL_WORKERS_FLOOR, LOCAL_WORKERS_PER_CPU * n)


class ExecutorError(FjrError):
    """A bad ``--executor`` value or TLS file, Dask missing, or a scheduler that does not
    answer."""


@dataclass(frozen=True)
class DaskExecutor:
    """A parsed ``--executor``: ``local_workers`` for ``dask-local[:N]``, else ``address``;
    ``security``: the ``distributed.Security`` of a ``tls://`` address (None otherwise)."""

    address: str | None = None
    local_workers: int | None = None
    security: Any = field(default=None, compare=False, repr=False)

    @property
    def label(self) -> str:
        if self.address is not None:
            return f"the Dask scheduler at {self.address}"
        return f"a Dask LocalCluster of {self.local_workers} worker process(es)"

    @property
    def warning(self) -> str | None:
        """One line for a ``tcp://`` address that is not loopback (None otherwise)."""
        if self.address is None or not self.address.startswith("tcp://"):
            return None
        m = _REMOTE.match(self.address)
        host = m.group(2) if m else ""
        if _is_loopback(host):
            return None
        return (
            f"warning: --executor {self.address}: plain TCP is unauthenticated and "
            "unencrypted: anyone who can reach that scheduler can run code on its workers and "
            "send back results that fjr-mj unpickles (code execution here); use tls:// with "
            "--tls-ca-file, --tls-cert, --tls-key"
        )


def _is_loopback(host: str) -> bool:
    """``localhost`` or a loopback IP literal (names are not resolved: any other is remote)."""
    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def parse_executor(
    text: str,
    *,
    tls_ca_file: str | None = None,
    tls_cert: str | None = None,
    tls_key: str | None = None,
) -> DaskExecutor:
    """Parse ``dask-local``, ``dask-local:N``, ``tls://HOST:PORT`` or ``tcp://HOST:PORT``.

    For ``tls://`` the TLS files (PEM paths) are loaded here, so that a missing or bad one is
    reported before anything runs; without them, Dask's configuration
    (``distributed.comm.tls.*``) must name a CA file and a client certificate.

    Raises:
        ExecutorError: anything else; N above :func:`max_local_workers`; TLS files given
            without a ``tls://`` address, missing, unreadable or not a certificate and key;
            ``tls://`` without them and without Dask's TLS configuration; a port outside
            1..65535.
    """
    tls = {"--tls-ca-file": tls_ca_file, "--tls-cert": tls_cert, "--tls-key": tls_key}
    given = [k for k, v in tls.items() if v is not None]
    m = _LOCAL.match(text)
    if m:
        if given:
            raise ExecutorError(f"{', '.join(given)}: only with --executor tls://HOST:PORT")
        return DaskExecutor(local_workers=_local_count(text, m.group(1)))
    r = _REMOTE.match(text)
    if r is None:
        raise ExecutorError(
            f"--executor {text!r}: expected dask-local, dask-local:N, tls://HOST:PORT or "
            "tcp://HOST:PORT"
        )
    if not 1 <= int(r.group(3)) <= 65535:
        raise ExecutorError(f"--executor {text}: expected a port in 1..65535")
    if r.group(1) == "tcp":
        if given:
            raise ExecutorError(
                f"{', '.join(given)}: only with a tls:// address (--executor {text} is plain "
                "TCP; the scheduler's TLS address starts with tls://)"
            )
        return DaskExecutor(address=text)
    for flag in given:
        _check_readable(flag, tls[flag])  # type: ignore[arg-type]
    return DaskExecutor(address=text, security=_security(text, tls_ca_file, tls_cert, tls_key))


def _local_count(text: str, digits: str | None) -> int:
    if digits is None:
        n = usable_cpus()
    elif len(digits.lstrip("0")) > 6:  # no int() of thousands of digits
        n = 10**7
    else:
        n = int(digits)
    if n < 1:
        raise ExecutorError(f"--executor {text}: expected at least 1 worker")
    top = max_local_workers()
    if n > top:
        raise ExecutorError(
            f"--executor {text}: at most {top} local worker processes here "
            f"({LOCAL_WORKERS_PER_CPU} per usable CPU, {usable_cpus()} CPU(s), and at least "
            f"{LOCAL_WORKERS_FLOOR}); for more, start a Dask cluster and use tls://HOST:PORT"
        )
    return n


def _check_readable(flag: str, path: str) -> None:
    if not path:
        raise ExecutorError(f"{flag}: expected a file path, got an empty one")
    if not os.path.isfile(path):
        raise ExecutorError(f"{flag} {path}: no such file (expected a PEM file)")
    try:
        with open(path, "rb") as f:
            f.read(1)
    except OSError as e:
        raise ExecutorError(f"{flag} {path}: cannot read it: {e.strerror or e}") from None


def _security(address: str, ca: str | None, cert: str | None, key: str | None) -> Any:
    """A ``distributed.Security`` for a client of ``address``, its TLS context built once to
    prove the files load (encryption required).

    Raises:
        ExecutorError: Dask missing; no CA file or client certificate (neither given nor in
            Dask's configuration); files that do not load as a CA, certificate and key.
    """
    import ssl

    distributed = _import_distributed()
    kw = {
        k: v
        for k, v in (("tls_ca_file", ca), ("tls_client_cert", cert), ("tls_client_key", key))
        if v is not None
    }
    sec = distributed.Security(require_encryption=True, **kw)
    if not sec.tls_ca_file or not sec.tls_client_cert:
        raise ExecutorError(
            f"--executor {address}: TLS needs the cluster's CA certificate and a client "
            "certificate and key: give --tls-ca-file, --tls-cert and --tls-key (PEM files), or "
            "set distributed.comm.tls.ca-file, distributed.comm.tls.client.cert and "
            "distributed.comm.tls.client.key in Dask's configuration"
        )
    try:
        sec.get_connection_args("client")
    except (ssl.SSLError, OSError, ValueError) as e:
        key_text = sec.tls_client_key or "in the certificate file"
        raise ExecutorError(
            f"--executor {address}: the TLS files do not load (CA {_shown(sec.tls_ca_file)}, "
            f"certificate {_shown(sec.tls_client_cert)}, key {_shown(key_text)}): {e}"
        ) from None
    return sec


def _shown(value: str) -> str:
    """A TLS setting for a message: a path as it is, PEM text held in the config as such."""
    return "(PEM text from Dask's configuration)" if "\n" in value else value


def _can_make_certificates() -> bool:
    """Whether ``distributed.Security.temporary()`` works here (it needs ``cryptography``,
    which the ``dask`` extra installs): ``dask-local`` then speaks TLS with certificates
    made for the one sweep, so that nobody else on 127.0.0.1 can submit work to it."""
    try:
        import cryptography  # noqa: F401
    except ImportError:
        return False
    return True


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
            tls = _can_make_certificates()
            with _sigint_ignored():  # inherited: Ctrl-C reaches this process alone
                cluster = distributed.LocalCluster(
                    n_workers=n,
                    threads_per_worker=1,
                    processes=processes,
                    host="127.0.0.1",
                    dashboard_address=None,
                    silence_logs=logging.ERROR,
                    # throwaway certificates: another user of this machine cannot connect
                    security=True if tls else None,
                    protocol="tls" if tls else None,
                )
            address, security = cluster.scheduler_address, cluster.security
        else:
            address, security = which.address, which.security
        client = _connect(distributed, address, security)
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


def _connect(distributed: Any, address: str, security: Any) -> Any:
    """A ``distributed.Client`` of ``address`` (``security``: a tls:// address's settings).

    Raises:
        ExecutorError: no scheduler answers in :data:`CONNECT_TIMEOUT_S`, or the TLS
            handshake fails (a certificate the other side does not accept).
    """
    try:
        return distributed.Client(
            address, timeout=CONNECT_TIMEOUT_S, set_as_default=False, security=security
        )
    except (OSError, TimeoutError) as e:
        if security is None:
            hint = ""
            if address.startswith("tcp://"):
                hint = "; if that scheduler speaks TLS, its address starts with tls://"
            raise ExecutorError(
                f"--executor {address}: no Dask scheduler answers ({e}){hint}"
            ) from None
        raise ExecutorError(
            f"--executor {address}: cannot connect over TLS ({e}); check that a scheduler runs "
            "there, that the CA file is the one that signed its certificate, and that it "
            "accepts this client's certificate"
        ) from None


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
