"""The secure profile (issue 6): Zenoh's TLS transport with mutual authentication and its ACL.

Topology: one zenoh **router** holds the access-control rules and listens on TLS only, with
mTLS; the world, every robot, every monitor and the launcher are zenoh **clients** of it. A
client has exactly one link, to the router, so every message crosses the router, and the
router's ACL checks each message against the certificate common name (CN) of the link it came
in on (zenoh's `access_control` interceptor, ingress flow). Peers would talk to each other
directly (gossip scouting) and bypass the router's rules: that is why this profile uses client
mode. See deploy/secure/README.md.

Identities (certificate CN): ``world``, ``robot-<nrid>``, ``monitor``, ``launcher``; the router's
certificate has CN ``router`` and its host names and addresses as subjectAltName, which clients
check (``verify_name_on_connect``).

What this module gives:

- `make_certs(dir, nrids)`: a test CA and one certificate per process (the `cryptography`
  package when installed, otherwise the ``openssl`` command line).
- `acl_config(swarm_id, nrids)`: the ``access_control`` section.
- `router_config(...)`, `client_config(...)`: whole zenoh configs as dicts;
  `write_config(path, conf)` writes one (JSON is valid JSON5).
- `prepare(out_dir, nrids, ...)`: everything `swarm up --secure` needs for one run folder.
- `write_bundles(certs, out, nrids, ...)`: one self-contained folder per process (its key,
  certificate, the CA certificate and its config); the compose demo's `pki` service.
- ``python -m launcher.secure certs|configs|bundles|router``: the same from a shell
  (deploy/secure/, deploy/docker-compose.secure.yml).

>>> acl = acl_config("demo", [1, 2])
>>> [r["id"] for r in acl["rules"]][:3]
['read', 'egress', 'world-publish']
>>> sorted(s["cert_common_names"][0] for s in acl["subjects"])
['launcher', 'monitor', 'robot-1', 'robot-2', 'world']
"""

from __future__ import annotations

import argparse
import contextlib
import datetime as _dt
import ipaddress
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from swarm.keys import NRID_MAX, validate_swarm_id

ROUTER = "router"
WORLD = "world"
MONITOR = "monitor"
LAUNCHER = "launcher"
CA_CERT = "ca.pem"
CA_KEY = "ca-key.pem"
CERT_DAYS = 30  # [days] validity of the test certificates
DEFAULT_ROUTER_HOSTS = ("127.0.0.1", "localhost")
READY_LINE = "secure router ready"
ROUTER_START_TIMEOUT_S = 10.0  # [s]


class SecureProfileError(RuntimeError):
    """The secure profile could not be set up; the one-line message says why."""


def robot_name(nrid: int) -> str:
    """Certificate common name of robot `nrid`.

    >>> robot_name(3)
    'robot-3'
    """
    if isinstance(nrid, bool) or not isinstance(nrid, int) or not 1 <= nrid <= NRID_MAX:
        raise ValueError(f"nRID must be an integer in 1..{NRID_MAX}, got {nrid!r}")
    return f"robot-{nrid}"


def process_names(nrids: Iterable[int], monitors: int = 1) -> list[str]:
    """Every client identity of a swarm: world, robot-<n>..., monitor[-k]..., launcher.

    >>> process_names([1, 2], monitors=2)
    ['world', 'robot-1', 'robot-2', 'monitor', 'monitor-2', 'launcher']
    """
    names = [WORLD, *(robot_name(n) for n in sorted(set(nrids)))]
    names += [monitor_name(k) for k in range(1, monitors + 1)]
    return [*names, LAUNCHER]


def monitor_name(k: int = 1) -> str:
    """CN of the k-th monitor: ``monitor``, ``monitor-2``, ..."""
    return MONITOR if k == 1 else f"{MONITOR}-{k}"


def cert_path(certs_dir: Path | str, name: str) -> Path:
    return Path(certs_dir) / f"{name}.pem"


def key_path(certs_dir: Path | str, name: str) -> Path:
    return Path(certs_dir) / f"{name}-key.pem"


# -- certificates --------------------------------------------------------------------------


def _split_hosts(hosts: Iterable[str]) -> tuple[list[str], list[str]]:
    dns, ips = [], []
    for h in hosts:
        try:
            ips.append(str(ipaddress.ip_address(h)))
        except ValueError:
            dns.append(h)
    return dns, ips


def certificate_backend() -> str | None:
    """How this machine can make certificates: "cryptography", "openssl" or None."""
    try:
        import cryptography  # noqa: F401
    except ImportError:
        return "openssl" if shutil.which("openssl") else None
    return "cryptography"


def _backend(backend: str) -> str:
    if backend not in ("auto", "cryptography", "openssl"):
        raise ValueError(f"backend: expected auto, cryptography or openssl, got {backend!r}")
    found = certificate_backend()
    if backend == "cryptography" and found != "cryptography":
        raise SecureProfileError(
            "the cryptography package is missing: pip install 'swarm-formation[secure]'"
        )
    if backend == "openssl" or found == "openssl":
        if shutil.which("openssl") is None:
            raise SecureProfileError("the openssl command is missing")
        return "openssl"
    if found is None:
        raise SecureProfileError(
            "cannot make certificates: install the cryptography package "
            "(pip install 'swarm-formation[secure]') or the openssl command"
        )
    return found


def _write_private(path: Path, data: bytes) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(data)


@dataclass(frozen=True)
class CertSet:
    """Where the certificates of one swarm are (``<dir>/<name>.pem``, ``<name>-key.pem``)."""

    dir: Path
    names: tuple[str, ...]
    router_hosts: tuple[str, ...]

    @property
    def ca(self) -> Path:
        return self.dir / CA_CERT


def make_certs(
    out_dir: Path | str,
    nrids: Iterable[int],
    *,
    monitors: int = 1,
    router_hosts: Sequence[str] = DEFAULT_ROUTER_HOSTS,
    extra_names: Sequence[str] = (),
    days: int = CERT_DAYS,
    backend: str = "auto",
) -> CertSet:
    """A test CA and one certificate per process of the swarm, in `out_dir`.

    The router's certificate names `router_hosts` (IP addresses and DNS names the clients
    connect to) in its subjectAltName. Keys are ECDSA P-256 in PKCS#8 PEM, mode 0600. An
    existing CA in `out_dir` is reused, so certificates can be added later. `extra_names`
    adds client identities (e.g. an untrusted name for tests).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if not router_hosts:
        raise ValueError("router_hosts: expected at least one host name or address")
    names = (*process_names(nrids, monitors), *extra_names)
    how = _backend(backend)
    make = _make_with_cryptography if how == "cryptography" else _make_with_openssl
    make(out, names, tuple(router_hosts), days)
    return CertSet(out, names, tuple(router_hosts))


def _make_with_cryptography(out: Path, names: Sequence[str], hosts: Sequence[str], days: int):
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    now = _dt.datetime.now(_dt.timezone.utc) - _dt.timedelta(minutes=5)
    until = now + _dt.timedelta(days=days)

    def pem_key(k) -> bytes:
        return k.private_bytes(
            serialization.Encoding.PEM,
            serialization.PrivateFormat.PKCS8,
            serialization.NoEncryption(),
        )

    def cn(name: str) -> x509.Name:
        return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name)])

    ca_cert_file, ca_key_file = out / CA_CERT, out / CA_KEY
    if ca_cert_file.exists() and ca_key_file.exists():
        ca_key = serialization.load_pem_private_key(ca_key_file.read_bytes(), None)
        ca_cert = x509.load_pem_x509_certificate(ca_cert_file.read_bytes())
    else:
        ca_key = ec.generate_private_key(ec.SECP256R1())
        ca_name = cn("swarm test CA")
        ca_cert = (
            x509.CertificateBuilder()
            .subject_name(ca_name)
            .issuer_name(ca_name)
            .public_key(ca_key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(now)
            .not_valid_after(now + _dt.timedelta(days=days + 1))
            .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
            .add_extension(
                x509.KeyUsage(
                    digital_signature=False,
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
            )
            .add_extension(
                x509.SubjectKeyIdentifier.from_public_key(ca_key.public_key()), critical=False
            )
            .sign(ca_key, hashes.SHA256())
        )
        _write_private(ca_key_file, pem_key(ca_key))
        ca_cert_file.write_bytes(ca_cert.public_bytes(serialization.Encoding.PEM))

    def leaf(name: str, server: bool) -> None:
        key = ec.generate_private_key(ec.SECP256R1())
        if server:
            dns, ips = _split_hosts(hosts)
            sans = [x509.DNSName(d) for d in dns] + [
                x509.IPAddress(ipaddress.ip_address(i)) for i in ips
            ]
            eku = [ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]
        else:
            sans = [x509.DNSName(name)]
            eku = [ExtendedKeyUsageOID.CLIENT_AUTH]
        cert = (
            x509.CertificateBuilder()
            .subject_name(cn(name))
            .issuer_name(ca_cert.subject)
            .public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(now)
            .not_valid_after(until)
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(
                x509.KeyUsage(
                    digital_signature=True,
                    content_commitment=False,
                    key_encipherment=False,
                    data_encipherment=False,
                    key_agreement=False,
                    key_cert_sign=False,
                    crl_sign=False,
                    encipher_only=False,
                    decipher_only=False,
                ),
                critical=True,
            )
            .add_extension(x509.ExtendedKeyUsage(eku), critical=False)
            .add_extension(x509.SubjectAlternativeName(sans), critical=False)
            .add_extension(
                x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()),
                critical=False,
            )
            .sign(ca_key, hashes.SHA256())
        )
        _write_private(key_path(out, name), pem_key(key))
        cert_path(out, name).write_bytes(cert.public_bytes(serialization.Encoding.PEM))

    leaf(ROUTER, server=True)
    for name in names:
        leaf(name, server=False)


def _openssl(*args: str) -> None:
    res = subprocess.run(["openssl", *args], capture_output=True, text=True, check=False)
    if res.returncode != 0:
        last = (res.stderr.strip().splitlines() or ["?"])[-1]
        raise SecureProfileError(f"openssl {args[0]} failed: {last}")


def _make_with_openssl(out: Path, names: Sequence[str], hosts: Sequence[str], days: int):
    ca_cert, ca_key = out / CA_CERT, out / CA_KEY
    ec = ("-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:P-256", "-nodes")
    if not (ca_cert.exists() and ca_key.exists()):
        _openssl(
            "req", "-x509", *ec, "-keyout", str(ca_key), "-out", str(ca_cert),
            "-days", str(days + 1), "-subj", "/CN=swarm test CA",
            "-addext", "basicConstraints=critical,CA:TRUE,pathlen:0",
            "-addext", "keyUsage=critical,keyCertSign,cRLSign",
        )  # fmt: skip
        os.chmod(ca_key, 0o600)
    with tempfile.TemporaryDirectory() as tmp:

        def leaf(name: str, server: bool) -> None:
            if server:
                dns, ips = _split_hosts(hosts)
                san = ",".join([f"DNS:{d}" for d in dns] + [f"IP:{i}" for i in ips])
                eku = "serverAuth,clientAuth"
            else:
                san, eku = f"DNS:{name}", "clientAuth"
            ext = Path(tmp) / f"{name}.ext"
            ext.write_text(
                "basicConstraints=critical,CA:FALSE\n"
                "keyUsage=critical,digitalSignature\n"
                f"extendedKeyUsage={eku}\n"
                f"subjectAltName={san}\n"
                "authorityKeyIdentifier=keyid\n"
            )
            csr = Path(tmp) / f"{name}.csr"
            key = key_path(out, name)
            _openssl(
                "req", "-new", *ec, "-keyout", str(key), "-out", str(csr), "-subj", f"/CN={name}"
            )
            os.chmod(key, 0o600)
            _openssl(
                "x509", "-req", "-in", str(csr), "-CA", str(ca_cert), "-CAkey", str(ca_key),
                "-CAcreateserial", "-CAserial", str(Path(tmp) / "ca.srl"),
                "-out", str(cert_path(out, name)), "-days", str(days), "-sha256",
                "-extfile", str(ext),
            )  # fmt: skip

        leaf(ROUTER, server=True)
        for name in names:
            leaf(name, server=False)


# -- access control ------------------------------------------------------------------------

READ_MESSAGES = (
    "declare_subscriber",
    "declare_liveliness_subscriber",
    "liveliness_query",
    "query",
)
ALL_MESSAGES = (
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "reply",
    "declare_queryable",
    "liveliness_token",
    "declare_liveliness_subscriber",
    "liveliness_query",
)


def _rule(rid: str, messages: Sequence[str], keys: Sequence[str], flow: str = "ingress") -> dict:
    return {
        "id": rid,
        "messages": list(messages),
        "flows": [flow],
        "permission": "allow",
        "key_exprs": list(keys),
    }


def acl_config(
    swarm_id: str, nrids: Iterable[int], *, monitors: int = 1, enabled: bool = True
) -> dict:
    """The router's ``access_control`` section: default deny, allow-rules per identity.

    Every rule is checked on the router, on the message as it comes in from a client (ingress)
    and, for the ``egress`` rule, as it goes out to one. Subjects are certificate CNs.

    - everyone known (world, robots, monitors, launcher): subscribe, liveliness-subscribe,
      query under ``swarm/<id>/**`` (read), and receive anything under it (egress);
    - ``world``: put ``robot/*/sensors``, ``world/clock``, ``world/truth``, ``events``;
      declare the ``world/mission`` queryable and reply on it;
    - ``robot-<n>``: put ``robot/<n>/pose``, ``robot/<n>/cmd``, ``formation``, ``events``;
      declare the ``robot/<n>/alive`` token; declare the ``formation`` queryable, reply on it;
    - ``launcher``: put ``events`` (fault injection notes);
    - ``monitor``: nothing more (read-only).

    Nobody may ``delete``. A CN that is not listed, or no certificate at all, gets nothing.
    """
    p = f"swarm/{validate_swarm_id(swarm_id)}"
    nrids = sorted(set(nrids))
    readers = [WORLD, *(robot_name(n) for n in nrids), LAUNCHER]
    readers += [monitor_name(k) for k in range(1, monitors + 1)]
    rules = [
        _rule("read", READ_MESSAGES, [f"{p}/**"]),
        _rule("egress", ALL_MESSAGES, [f"{p}/**"], flow="egress"),
        _rule(
            "world-publish",
            ["put"],
            [f"{p}/robot/*/sensors", f"{p}/world/clock", f"{p}/world/truth", f"{p}/events"],
        ),
        _rule("world-mission", ["declare_queryable", "reply"], [f"{p}/world/mission"]),
        _rule("launcher-publish", ["put"], [f"{p}/events"]),
        _rule("robot-formation", ["put", "declare_queryable", "reply"], [f"{p}/formation"]),
        _rule("robot-events", ["put"], [f"{p}/events"]),
    ]
    subjects = [{"id": n, "cert_common_names": [n]} for n in readers]
    policies = [
        {"id": "read", "rules": ["read", "egress"], "subjects": list(readers)},
        {"id": "world", "rules": ["world-publish", "world-mission"], "subjects": [WORLD]},
        {"id": "launcher", "rules": ["launcher-publish"], "subjects": [LAUNCHER]},
    ]
    robots = [robot_name(n) for n in nrids]
    if robots:
        policies.append(
            {"id": "robots", "rules": ["robot-formation", "robot-events"], "subjects": robots}
        )
    for n in nrids:
        r = robot_name(n)
        rules.append(_rule(f"{r}-own", ["put"], [f"{p}/robot/{n}/pose", f"{p}/robot/{n}/cmd"]))
        rules.append(_rule(f"{r}-alive", ["liveliness_token"], [f"{p}/robot/{n}/alive"]))
        policies.append({"id": r, "rules": [f"{r}-own", f"{r}-alive"], "subjects": [r]})
    return {
        "enabled": enabled,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


# -- zenoh configs -------------------------------------------------------------------------


def _tls_endpoint(host: str, port: int) -> str:
    try:
        if ipaddress.ip_address(host).version == 6:
            host = f"[{host}]"
    except ValueError:
        pass
    return f"tls/{host}:{int(port)}"


def router_config(
    certs_dir: Path | str,
    listen: Sequence[str],
    swarm_id: str,
    nrids: Iterable[int],
    *,
    monitors: int = 1,
    lease_ms: int = 1000,
) -> dict:
    """Zenoh config of the router: TLS-only listener with mTLS, multicast off, the ACL on."""
    d = Path(certs_dir).resolve()
    return {
        "mode": "router",
        "listen": {"endpoints": list(listen)},
        "connect": {"endpoints": []},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {
            "link": {
                "protocols": ["tls"],
                "tx": {"lease": int(lease_ms)},
                "tls": {
                    "root_ca_certificate": str(d / CA_CERT),
                    "listen_private_key": str(key_path(d, ROUTER)),
                    "listen_certificate": str(cert_path(d, ROUTER)),
                    "enable_mtls": True,
                    "verify_name_on_connect": True,
                },
            }
        },
        "access_control": acl_config(swarm_id, nrids, monitors=monitors),
    }


def client_config(
    certs_dir: Path | str,
    name: str | None,
    connect: Sequence[str],
    *,
    lease_ms: int = 1000,
) -> dict:
    """Zenoh config of one process: client of the router over TLS, with `name`'s certificate.

    `name=None` gives a client with the CA but no certificate of its own (for tests: the
    router refuses it).
    """
    d = Path(certs_dir).resolve()
    tls: dict[str, object] = {
        "root_ca_certificate": str(d / CA_CERT),
        "verify_name_on_connect": True,
        "enable_mtls": name is not None,
    }
    if name is not None:
        tls["connect_private_key"] = str(key_path(d, name))
        tls["connect_certificate"] = str(cert_path(d, name))
    return {
        "mode": "client",
        "connect": {"endpoints": list(connect)},
        "listen": {"endpoints": []},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {"link": {"protocols": ["tls"], "tx": {"lease": int(lease_ms)}, "tls": tls}},
    }


def write_config(path: Path | str, conf: dict) -> Path:
    """Write `conf` as a zenoh JSON5 config file (plain JSON is JSON5)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(conf, indent=2) + "\n")
    return path


def write_bundles(
    certs_dir: Path | str,
    out_dir: Path | str,
    nrids: Iterable[int],
    *,
    connect: Sequence[str],
    listen: Sequence[str],
    swarm_id: str = "default",
    monitors: int = 1,
    lease_ms: int = 1000,
) -> dict[str, Path]:
    """One folder per identity, ``<out_dir>/<name>/``, holding only what that process needs.

    Each folder (mode 0700) has ``ca.pem``, ``<name>.pem``, ``<name>-key.pem`` (0600) and
    ``<name>.json5`` (the router's: ``router.json5``, with the ACL), whose certificate paths
    point into that same folder: a folder used at the same path where it was written (a
    compose volume mounted at the same path in the consumer, or a folder copied to the same
    path on a host) is complete on its own. `certs_dir` must hold the certificates (see
    `make_certs`); the CA key is never copied. Returns name -> folder.
    """
    src = Path(certs_dir)
    nrids = sorted(set(nrids))
    names = [ROUTER, *process_names(nrids, monitors)]
    missing = [n for n in names if not (cert_path(src, n).exists() and key_path(src, n).exists())]
    if missing or not (src / CA_CERT).exists():
        raise SecureProfileError(f"{src}: no certificate for {', '.join(missing) or 'the CA'}")
    folders: dict[str, Path] = {}
    for name in names:
        d = Path(out_dir) / name
        d.mkdir(parents=True, exist_ok=True)
        os.chmod(d, 0o700)
        for stale in d.iterdir():  # a folder holds one identity, nothing left from before
            if stale.is_file() and stale.name.endswith((".pem", ".json5")):
                stale.unlink()
        shutil.copyfile(src / CA_CERT, d / CA_CERT)
        shutil.copyfile(cert_path(src, name), cert_path(d, name))
        _write_private(key_path(d, name), key_path(src, name).read_bytes())
        if name == ROUTER:
            conf = router_config(d, listen, swarm_id, nrids, monitors=monitors, lease_ms=lease_ms)
        else:
            conf = client_config(d, name, connect, lease_ms=lease_ms)
        write_config(d / f"{name}.json5", conf)
        folders[name] = d
    return folders


@dataclass(frozen=True)
class SecureRun:
    """What `swarm up --secure` needs: the router to start first, one config per process."""

    endpoint: str  # tls/127.0.0.1:<port>, where the router listens
    router_config: Path
    router_cmd: list[str]
    configs: dict[str, Path] = field(default_factory=dict)  # CN -> --zenoh-config path
    certs: Path | None = None

    def robot(self, nrid: int) -> Path:
        return self.configs[robot_name(nrid)]


def prepare(
    out_dir: Path | str,
    nrids: Iterable[int],
    *,
    swarm_id: str = "default",
    port: int | None = None,
    certs_dir: Path | str | None = None,
    lease_ms: int = 1000,
) -> SecureRun:
    """Certificates (unless `certs_dir` has them), router and client configs in `out_dir`.

    Loopback only: the router listens on ``tls/127.0.0.1:<port>`` (a free port by default).
    """
    from swarm.transport import free_tcp_port

    out = Path(out_dir)
    nrids = sorted(set(nrids))
    certs = Path(certs_dir) if certs_dir is not None else out / "certs"
    needed = [ROUTER, *process_names(nrids)]
    if not all(cert_path(certs, n).exists() and key_path(certs, n).exists() for n in needed):
        make_certs(certs, nrids)
    endpoint = _tls_endpoint("127.0.0.1", port if port is not None else free_tcp_port())
    zdir = out / "zenoh"
    router = write_config(
        zdir / "router.json5",
        router_config(certs, [endpoint], swarm_id, nrids, lease_ms=lease_ms),
    )
    configs = {
        name: write_config(
            zdir / f"{name}.json5", client_config(certs, name, [endpoint], lease_ms=lease_ms)
        )
        for name in process_names(nrids)
    }
    cmd = [sys.executable, "-m", "launcher.secure", "router", str(router)]
    return SecureRun(endpoint, router, cmd, configs, certs)


# -- a minimal router process --------------------------------------------------------------


def start_router(
    run: SecureRun, log_path: Path | str, timeout_s: float = ROUTER_START_TIMEOUT_S
) -> subprocess.Popen:
    """Start `run`'s router in its own process group; return once it listens.

    Output goes to `log_path`. Raises SecureProfileError (with the log's last line) when the
    router exits or is not ready within `timeout_s`; the process is ended then. The caller
    ends it by its PID (``os.killpg(proc.pid, SIGTERM)``) after every client.
    """
    log_path = Path(log_path)
    with log_path.open("wb") as log:
        proc = subprocess.Popen(
            run.router_cmd,
            stdout=log,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            start_new_session=True,
        )
    deadline = time.monotonic() + timeout_s
    while True:
        text = log_path.read_text(errors="replace")
        if READY_LINE in text:
            return proc
        if proc.poll() is not None or time.monotonic() > deadline:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
            last = (text.strip().splitlines() or ["no output"])[-1]
            raise SecureProfileError(f"the secure router did not start ({log_path}): {last}")
        time.sleep(0.02)  # polling period of the readiness check


def _one_line(e: BaseException) -> str:
    """A zenoh error without its Rust source locations."""
    return " ".join(re.sub(r"\s+at\s+\S+\.rs:\d+\.?", "", str(e)).split())


def run_router(config_path: Path | str, ready_out=None) -> int:
    """Run a zenoh router with the config at `config_path` until SIGINT/SIGTERM.

    Prints `READY_LINE` on stdout once the session is open (its listener is bound then).
    """
    import zenoh

    zenoh.try_init_log_from_env()  # RUST_LOG=zenoh::net::routing::interceptor=trace: ACL decisions
    try:
        conf = zenoh.Config.from_file(str(config_path))
    except zenoh.ZError as e:
        print(f"secure router: bad config {config_path}: {_one_line(e)}", file=sys.stderr)
        return 2
    stop = threading.Event()
    old = {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        try:
            session = zenoh.open(conf)
        except zenoh.ZError as e:
            print(f"secure router: cannot open: {_one_line(e)}", file=sys.stderr)
            return 1
        with session:
            out = ready_out or sys.stdout
            print(f"{READY_LINE} zid={session.info.zid()}", file=out, flush=True)
            stop.wait()
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    return 0


def _parse_nrids(text: str) -> list[int]:
    """``1-3,5`` -> [1, 2, 3, 5].

    >>> _parse_nrids("1-3,5")
    [1, 2, 3, 5]
    """
    out: list[int] = []
    try:
        for part in text.split(","):
            lo, _, hi = part.strip().partition("-")
            out += range(int(lo), int(hi or lo) + 1)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected nRIDs like 1-5 or 1,2,4, got {text!r}"
        ) from None
    for n in out:
        if not 1 <= n <= NRID_MAX:
            raise argparse.ArgumentTypeError(f"nRID {n}: expected 1..{NRID_MAX}")
    return sorted(set(out))


def _router_endpoints(router: str, listen: str | None) -> tuple[list[str], list[str]]:
    """``HOST:PORT`` of --router and --listen -> (connect, listen) TLS endpoints.

    >>> _router_endpoints("router:7447", None)
    (['tls/router:7447'], ['tls/router:7447'])
    """
    out = []
    for flag, value in (("--router", router), ("--listen", listen or router)):
        host, _, port = value.rpartition(":")
        if not host or not port.isdigit():
            raise ValueError(f"{flag}: expected HOST:PORT, got {value!r}")
        out.append([_tls_endpoint(host.strip("[]"), int(port))])
    return out[0], out[1]


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m launcher.secure", description="secure profile: certificates, configs"
    )
    sub = parser.add_subparsers(dest="command", required=True)
    c = sub.add_parser("certs", help="make a test CA and per-process certificates")
    c.add_argument("--out", required=True, help="folder for the certificates")
    c.add_argument("--robots", type=_parse_nrids, default=[1, 2, 3], help="nRIDs, e.g. 1-5")
    c.add_argument("--monitors", type=int, default=1)
    c.add_argument(
        "--router-host",
        action="append",
        default=[],
        help="address or DNS name clients use to reach the router (repeatable)",
    )
    c.add_argument("--days", type=int, default=CERT_DAYS)
    c.add_argument("--backend", choices=("auto", "cryptography", "openssl"), default="auto")
    g = sub.add_parser("configs", help="write router and per-process zenoh configs")
    g.add_argument("--certs", required=True, help="folder made by `certs`")
    g.add_argument("--out", required=True, help="folder for the .json5 files")
    g.add_argument("--robots", type=_parse_nrids, default=[1, 2, 3])
    g.add_argument("--monitors", type=int, default=1)
    g.add_argument("--swarm-id", default="default")
    g.add_argument("--router", default="127.0.0.1:7447", help="HOST:PORT clients connect to")
    g.add_argument("--listen", default=None, help="router listen HOST:PORT (default: --router)")
    g.add_argument("--lease-ms", type=int, default=1000)
    b = sub.add_parser(
        "bundles",
        help="make the certificates and one self-contained folder per process (compose, hosts)",
    )
    b.add_argument(
        "--certs", required=True, help="the CA's folder: CA key and every certificate live here"
    )
    b.add_argument("--out", required=True, help="folder for <name>/ bundles")
    b.add_argument("--robots", type=_parse_nrids, default=[1, 2, 3])
    b.add_argument("--monitors", type=int, default=1)
    b.add_argument("--swarm-id", default="default")
    b.add_argument("--router", required=True, help="HOST:PORT clients connect to")
    b.add_argument("--listen", default=None, help="router listen HOST:PORT (default: --router)")
    b.add_argument(
        "--router-host",
        action="append",
        default=[],
        help="another name or address of the router for its certificate (repeatable)",
    )
    b.add_argument("--lease-ms", type=int, default=1000)
    b.add_argument("--days", type=int, default=CERT_DAYS)
    b.add_argument("--backend", choices=("auto", "cryptography", "openssl"), default="auto")
    r = sub.add_parser("router", help="run a zenoh router with a config file")
    r.add_argument("config")
    args = parser.parse_args(argv)
    try:
        if args.command == "certs":
            hosts = args.router_host or list(DEFAULT_ROUTER_HOSTS)
            cs = make_certs(
                args.out,
                args.robots,
                monitors=args.monitors,
                router_hosts=hosts,
                days=args.days,
                backend=args.backend,
            )
            print(
                f"certificates for router ({', '.join(hosts)}), {', '.join(cs.names)} in {cs.dir}"
            )
            print(f"keep {cs.dir / CA_KEY} off the robots: it signs new identities")
            return 0
        if args.command == "bundles":
            connect, listen = _router_endpoints(args.router, args.listen)
            host = args.router.rpartition(":")[0].strip("[]")
            make_certs(
                args.certs,
                args.robots,
                monitors=args.monitors,
                router_hosts=list(dict.fromkeys([host, *args.router_host])),
                days=args.days,
                backend=args.backend,
            )
            folders = write_bundles(
                args.certs,
                args.out,
                args.robots,
                connect=connect,
                listen=listen,
                swarm_id=args.swarm_id,
                monitors=args.monitors,
                lease_ms=args.lease_ms,
            )
            print(f"one folder per process in {args.out}: {', '.join(folders)}")
            print(f"{Path(args.certs) / CA_KEY} stays where it is: it signs new identities")
            return 0
        if args.command == "configs":
            connect, listen = _router_endpoints(args.router, args.listen)
            out = Path(args.out)
            write_config(
                out / "router.json5",
                router_config(
                    args.certs,
                    listen,
                    args.swarm_id,
                    args.robots,
                    monitors=args.monitors,
                    lease_ms=args.lease_ms,
                ),
            )
            for name in process_names(args.robots, args.monitors):
                write_config(
                    out / f"{name}.json5",
                    client_config(args.certs, name, connect, lease_ms=args.lease_ms),
                )
            print(f"router.json5 and one config per process in {out}")
            return 0
        return run_router(args.config)
    except (SecureProfileError, ValueError, OSError) as e:
        print(f"launcher.secure {args.command}: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    with contextlib.suppress(KeyboardInterrupt):
        sys.exit(main())
