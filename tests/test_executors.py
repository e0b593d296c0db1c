"""--executor: TLS to a real Dask scheduler (certificates made here), the plain-TCP warning,
the dask-local cap, and the bad values refused before anything runs."""

from __future__ import annotations

import datetime
import ipaddress
import json
import logging
from pathlib import Path

import pytest

from fjr_mj.cli import main
from fjr_mj.executors import (
    LOCAL_WORKERS_FLOOR,
    LOCAL_WORKERS_PER_CPU,
    ExecutorError,
    max_local_workers,
    parse_executor,
)
from fjr_mj.pool import usable_cpus

SCENARIO = {
    "name": "tls_sweep",
    "model": {"links": 1, "preset": "paper_sec6"},
    "controllers": [{"type": "pd", "kp": 40, "kd": 10}],
    "reference": {"type": "step", "target_deg": [30]},
    "duration_s": 0.1,
    "sweep": {"scale": {"link.mass": [0.9, 1.1]}},
}


# -- certificates ------------------------------------------------------------------------------


def _make_pki(where: Path, name: str) -> dict[str, Path]:
    """A self-signed CA and one certificate it signs (EC P-256), for 127.0.0.1; PEM files.

    Dask uses one certificate per role; the same leaf serves the scheduler, the workers and
    the client here (Dask checks that the peer's certificate chains to the CA, not its name).
    """
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import NameOID

    now = datetime.datetime.now(datetime.timezone.utc)
    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca_name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, f"{name} test CA")])
    ca = (
        x509.CertificateBuilder()
        .subject_name(ca_name)
        .issuer_name(ca_name)
        .public_key(ca_key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(minutes=5))
        .not_valid_after(now + datetime.timedelta(days=1))
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(
            x509.KeyUsage(
                digital_signature=True,
                content_commitment=False,
                key_encipherment=False,
                data_encipherment=False,
                key_agreement=False,
                key_cert_sign=True,
                crl_sign=True,
                encipher_only=False,
                decipher_only=False,
            ),
            critical=True,
        )  # fmt: skip
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(ca_key.public_key()), False)
        .sign(ca_key, hashes.SHA256())
    )
    key = ec.generate_private_key(ec.SECP256R1())
    leaf = (
        x509.CertificateBuilder()
        .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "127.0.0.1")]))
        .issuer_name(ca_name)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(minutes=5))
        .not_valid_after(now + datetime.timedelta(days=1))
        .add_extension(
            x509.SubjectAlternativeName([x509.IPAddress(ipaddress.ip_address("127.0.0.1"))]),
            critical=False,
        )
        .add_extension(
            x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()), False
        )
        .sign(ca_key, hashes.SHA256())
    )
    pem = serialization.Encoding.PEM
    files = {"ca": where / f"{name}-ca.pem", "cert": where / f"{name}-cert.pem"}
    files["key"] = where / f"{name}-key.pem"
    files["ca"].write_bytes(ca.public_bytes(pem))
    files["cert"].write_bytes(leaf.public_bytes(pem))
    files["key"].write_bytes(
        key.private_bytes(pem, serialization.PrivateFormat.PKCS8, serialization.NoEncryption())
    )
    return files


@pytest.fixture(scope="module")
def pki(tmp_path_factory):
    pytest.importorskip("cryptography")
    where = tmp_path_factory.mktemp("pki")
    return {"good": _make_pki(where, "cluster"), "other": _make_pki(where, "stranger")}


@pytest.fixture(scope="module")
def tls_cluster(pki):
    """A LocalCluster that speaks only mutually authenticated TLS on 127.0.0.1."""
    distributed = pytest.importorskip("distributed")
    f = pki["good"]
    sec = distributed.Security(
        tls_ca_file=str(f["ca"]),
        tls_scheduler_cert=str(f["cert"]), tls_scheduler_key=str(f["key"]),
        tls_worker_cert=str(f["cert"]), tls_worker_key=str(f["key"]),
        tls_client_cert=str(f["cert"]), tls_client_key=str(f["key"]),
        require_encryption=True,
    )  # fmt: skip
    with distributed.LocalCluster(
        n_workers=1,
        threads_per_worker=1,
        processes=False,
        protocol="tls",
        host="127.0.0.1",
        security=sec,
        dashboard_address=None,
        silence_logs=logging.ERROR,
    ) as cluster:
        assert cluster.scheduler_address.startswith("tls://127.0.0.1:")
        yield cluster.scheduler_address


def _scenario(tmp_path: Path) -> Path:
    p = tmp_path / "s.yaml"
    p.write_text(json.dumps(SCENARIO))
    return p


def _tls_flags(files: dict[str, Path]) -> list[str]:
    return [
        "--tls-ca-file", str(files["ca"]), "--tls-cert", str(files["cert"]),
        "--tls-key", str(files["key"]),
    ]  # fmt: skip


# -- TLS against a real scheduler --------------------------------------------------------------


def test_tls_scheduler_gives_what_a_local_run_gives(tmp_path, tls_cluster, pki, capsys):
    scn = _scenario(tmp_path)
    args = ["run", str(scn), "--quiet", "--no-recording"]
    assert main(args + ["--out", str(tmp_path / "tls"), "--executor", tls_cluster]
                + _tls_flags(pki["good"])) == 0  # fmt: skip
    assert "warning" not in capsys.readouterr().err
    assert main(args + ["--out", str(tmp_path / "local")]) == 0
    # same runs, same bytes: the batches are pure functions of their specs wherever they run
    a, b = tmp_path / "tls", tmp_path / "local"
    assert (a / "summary.json").read_bytes() == (b / "summary.json").read_bytes()
    assert sorted(p.name for p in a.glob("*.npz")) == sorted(p.name for p in b.glob("*.npz"))


def test_tls_from_dasks_own_config(tmp_path, tls_cluster, pki):
    import dask

    f = pki["good"]
    conf = {
        "distributed.comm.tls.ca-file": str(f["ca"]),
        "distributed.comm.tls.client.cert": str(f["cert"]),
        "distributed.comm.tls.client.key": str(f["key"]),
    }
    with dask.config.set(conf):
        rc = main(["run", str(_scenario(tmp_path)), "--quiet", "--no-recording",
                   "--out", str(tmp_path / "o"), "--executor", tls_cluster])  # fmt: skip
    assert rc == 0
    runs = json.loads((tmp_path / "o" / "summary.json").read_text())["runs"]
    assert [r["status"] for r in runs] == ["completed", "completed"]


def test_tls_with_a_certificate_from_another_ca_is_refused(
    tmp_path, tls_cluster, pki, capsys, monkeypatch
):
    import fjr_mj.executors as ex

    monkeypatch.setattr(ex, "CONNECT_TIMEOUT_S", 3)  # the handshake fails at once; bound it
    out = tmp_path / "o"
    rc = main(["run", str(_scenario(tmp_path)), "--quiet", "--out", str(out),
               "--executor", tls_cluster] + _tls_flags(pki["other"]))  # fmt: skip
    err = capsys.readouterr().err
    assert rc == 2, err
    assert err.startswith(f"error: --executor {tls_cluster}: ") and "Traceback" not in err
    assert not list(out.glob("*.npz"))


def test_tls_without_certificates_is_refused_before_anything_runs(tmp_path, capsys):
    pytest.importorskip("distributed")
    out = tmp_path / "o"
    rc = main(["run", str(_scenario(tmp_path)), "--out", str(out),
               "--executor", "tls://127.0.0.1:1"])  # fmt: skip
    err = capsys.readouterr().err
    assert rc == 2
    assert "--tls-ca-file, --tls-cert and --tls-key" in err and "Traceback" not in err
    assert not out.exists()  # nothing written, nothing run


def test_tls_files_checked_before_anything_runs(tmp_path, pki, capsys):
    pytest.importorskip("distributed")
    f = pki["good"]
    garbage = tmp_path / "garbage.pem"
    garbage.write_text("not a certificate\n")
    cases = [
        (["--tls-ca-file", str(tmp_path / "nope.pem"), "--tls-cert", str(f["cert"])],
         "--tls-ca-file"),
        (["--tls-ca-file", str(f["ca"]), "--tls-cert", str(garbage)], "do not load"),
        (["--tls-ca-file", str(f["ca"]), "--tls-cert", str(f["cert"]),
          "--tls-key", str(pki["other"]["key"])], "do not load"),  # key of another cert
    ]  # fmt: skip
    for flags, expected in cases:
        out = tmp_path / "o"
        rc = main(["run", str(_scenario(tmp_path)), "--out", str(out),
                   "--executor", "tls://127.0.0.1:1"] + flags)  # fmt: skip
        err = capsys.readouterr().err
        assert rc == 2 and expected in err and "Traceback" not in err, (flags, err)
        assert not out.exists()


def test_tls_flags_need_a_tls_address(tmp_path, pki, capsys):
    flags = ["--tls-ca-file", str(pki["good"]["ca"])]
    for where in ([], ["--executor", "tcp://127.0.0.1:8786"], ["--executor", "dask-local:1"]):
        rc = main(["run", str(_scenario(tmp_path)), "--out", str(tmp_path / "o")] + where + flags)
        err = capsys.readouterr().err
        assert rc == 2 and "only with" in err and "tls://" in err, err


# -- plain TCP, the local cap, bad values ------------------------------------------------------


def test_plain_tcp_to_another_host_warns_once():
    for addr in ("tcp://10.0.0.5:8786", "tcp://scheduler-host:8786", "tcp://[2001:db8::1]:8786"):
        w = parse_executor(addr).warning
        assert w is not None and "\n" not in w
        assert "unauthenticated" in w and "run code on its workers" in w and "unpickles" in w
    for addr in ("tcp://127.0.0.1:8786", "tcp://127.3.4.5:1", "tcp://localhost:8786",
                 "tcp://[::1]:8786", "dask-local:1"):  # fmt: skip
        assert parse_executor(addr).warning is None, addr


def test_the_tcp_warning_reaches_stderr_before_the_connection_fails(tmp_path, capsys, monkeypatch):
    pytest.importorskip("distributed")
    import fjr_mj.executors as ex

    monkeypatch.setattr(ex, "CONNECT_TIMEOUT_S", 0.5)
    # 192.0.2.0/24 is TEST-NET-1 (RFC 5737): never routed, so nothing answers
    rc = main(["run", str(_scenario(tmp_path)), "--quiet", "--out", str(tmp_path / "o"),
               "--executor", "tcp://192.0.2.1:8786"])  # fmt: skip
    err = capsys.readouterr().err
    assert rc == 2
    first = err.splitlines()[0]
    assert first.startswith("warning: --executor tcp://192.0.2.1:8786: plain TCP")
    assert "no Dask scheduler answers" in err and "Traceback" not in err


def test_dask_local_is_capped_before_anything_runs(tmp_path, capsys):
    top = max_local_workers()
    assert top == max(LOCAL_WORKERS_FLOOR, LOCAL_WORKERS_PER_CPU * usable_cpus())
    assert max_local_workers(1) == LOCAL_WORKERS_FLOOR and max_local_workers(64) == 256
    assert parse_executor(f"dask-local:{top}").local_workers == top
    for n in (str(top + 1), "100000", "9" * 5000):  # 5000 digits: past int()'s 4300 limit
        with pytest.raises(ExecutorError, match=f"at most {top} local worker processes"):
            parse_executor(f"dask-local:{n}")
    out = tmp_path / "o"
    assert main(["run", str(_scenario(tmp_path)), "--out", str(out),
                 "--executor", "dask-local:100000"]) == 2  # fmt: skip
    err = capsys.readouterr().err
    assert f"at most {top} local worker processes" in err and "Traceback" not in err
    assert not out.exists()


def test_bad_executor_values():
    for bad in ("tcp://x:0", "tcp://x:99999", "tls://x", "tcp://[::1:8786", "udp://x:1",
                "dask-local:-1", "tcp://a b:1"):  # fmt: skip
        with pytest.raises(ExecutorError):
            parse_executor(bad)
    assert parse_executor("tcp://[::1]:8786").address == "tcp://[::1]:8786"


def test_dask_local_speaks_tls_with_throwaway_certificates(pki):
    distributed = pytest.importorskip("distributed")

    from fjr_mj.executors import DaskExecutor, open_executor

    with open_executor(DaskExecutor(local_workers=1), processes=False) as (executor, n, _):
        assert n == 1 and executor.submit(sum, [40, 2]).result(timeout=30) == 42
        client = executor._client
        address = client.scheduler.address
        assert address.startswith("tls://127.0.0.1:")
        # a client holding certificates of another CA is turned away
        f = pki["other"]
        stranger = distributed.Security(
            tls_ca_file=str(f["ca"]), tls_client_cert=str(f["cert"]),
            tls_client_key=str(f["key"]), require_encryption=True,
        )  # fmt: skip
        with pytest.raises((OSError, TimeoutError)):
            distributed.Client(address, timeout=2, set_as_default=False, security=stranger)
