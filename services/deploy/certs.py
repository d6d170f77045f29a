"""A certificate authority and per-node certificates for a test fleet, made with the ``openssl`` binary.

Zenoh's TLS (rustls + webpki) wants X.509 v3 certificates: the CA with ``basicConstraints CA:TRUE``,
each node certificate with subject alternative names matching the name or address other nodes dial
(``verify_name_on_connect``) and both ``serverAuth`` and ``clientAuth`` so one certificate serves a
node as listener and, with mutual TLS, as connecting client. The certificate's common name is the
node name: zenoh's access control matches subjects on it (``cert_common_names``).

Layout written to ``out``::

    ca.pem  ca-key.pem            the fleet CA (keep ca-key.pem off the vehicle)
    <node>.pem  <node>-key.pem    one pair per node, key in PKCS#8, mode 0600
"""

from __future__ import annotations

import ipaddress
import os
import re
import shutil
import subprocess
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

_NODE_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.\-]{0,62}$")
DEFAULT_DAYS = 825  # below the 825-day ceiling some TLS stacks put on leaf certificates


class CertError(RuntimeError):
    """openssl is missing or refused what we asked (the message carries its stderr)."""


@dataclass(frozen=True)
class NodeSpec:
    """One node of the fleet: its name (= certificate CN) and the DNS names / IPs others dial it by."""

    name: str
    dns: tuple[str, ...] = ()
    ips: tuple[str, ...] = ()

    @classmethod
    def parse(cls, text: str) -> "NodeSpec":
        """``NAME[=SAN,SAN,...]`` where a SAN is an IP address or a DNS name, e.g. ``central=10.0.0.1,central.lan``."""
        name, _, rest = text.partition("=")
        name = name.strip()
        if not _NODE_NAME.match(name):
            raise ValueError(f"node name {name!r} may hold letters, digits, '_', '-', '.' (1-63 characters)")
        dns, ips = [name], []
        for item in filter(None, (s.strip() for s in rest.split(","))):
            try:
                ips.append(str(ipaddress.ip_address(item)))
            except ValueError:
                if not re.match(r"^[A-Za-z0-9*][A-Za-z0-9.\-]*$", item):
                    raise ValueError(f"{item!r} in {text!r} is neither an IP address nor a DNS name") from None
                dns.append(item)
        return cls(name, tuple(dict.fromkeys(dns)), tuple(ips))


@dataclass
class Fleet:
    """Paths of what :func:`make_fleet` wrote."""

    out: Path
    ca_cert: Path
    ca_key: Path
    nodes: dict[str, tuple[Path, Path]] = field(default_factory=dict)  # name -> (cert, key)

    def cert(self, node: str) -> Path:
        return self.nodes[node][0]

    def key(self, node: str) -> Path:
        return self.nodes[node][1]


def _openssl() -> str:
    exe = shutil.which("openssl")
    if exe is None:
        raise CertError("the openssl binary is not on PATH (apt-get install openssl)")
    return exe


def _run(*args: str) -> None:
    proc = subprocess.run([_openssl(), *args], capture_output=True, text=True)
    if proc.returncode != 0:
        raise CertError(f"openssl {args[0]} failed: {proc.stderr.strip()}")


def _private(path: Path) -> None:
    os.chmod(path, 0o600)


def make_ca(out: Path, name: str = "lostcargo fleet CA", days: int = DEFAULT_DAYS) -> tuple[Path, Path]:
    """Write ``ca.pem`` / ``ca-key.pem`` (EC P-256) into ``out``; returns their paths."""
    out.mkdir(parents=True, exist_ok=True)
    cert, key = out / "ca.pem", out / "ca-key.pem"
    _run("genpkey", "-algorithm", "EC", "-pkeyopt", "ec_paramgen_curve:P-256", "-out", str(key))
    _private(key)
    _run("req", "-x509", "-new", "-key", str(key), "-sha256", "-days", str(days), "-subj", f"/CN={name}",
         "-addext", "basicConstraints=critical,CA:TRUE", "-addext", "keyUsage=critical,keyCertSign,cRLSign",
         "-addext", "subjectKeyIdentifier=hash", "-out", str(cert))
    return cert, key


def make_node(out: Path, node: NodeSpec, ca_cert: Path, ca_key: Path, days: int = DEFAULT_DAYS) -> tuple[Path, Path]:
    """Write ``<node>.pem`` / ``<node>-key.pem`` signed by the CA; returns their paths."""
    out.mkdir(parents=True, exist_ok=True)
    cert, key = out / f"{node.name}.pem", out / f"{node.name}-key.pem"
    san = ",".join([*(f"DNS:{d}" for d in node.dns), *(f"IP:{ip}" for ip in node.ips)])
    _run("genpkey", "-algorithm", "EC", "-pkeyopt", "ec_paramgen_curve:P-256", "-out", str(key))
    _private(key)
    with tempfile.TemporaryDirectory() as tmp:
        csr, ext = Path(tmp) / "node.csr", Path(tmp) / "node.ext"
        _run("req", "-new", "-key", str(key), "-subj", f"/CN={node.name}", "-out", str(csr))
        ext.write_text(
            "basicConstraints=critical,CA:FALSE\n"
            "keyUsage=critical,digitalSignature,keyEncipherment\n"
            "extendedKeyUsage=serverAuth,clientAuth\n"
            f"subjectAltName={san}\n"
            "authorityKeyIdentifier=keyid\n"
        )
        _run("x509", "-req", "-in", str(csr), "-CA", str(ca_cert), "-CAkey", str(ca_key), "-CAcreateserial",
             "-days", str(days), "-sha256", "-extfile", str(ext), "-out", str(cert))
    serial = ca_cert.with_suffix(".srl")
    if serial.exists():
        serial.unlink()
    return cert, key


def make_fleet(out: Path, nodes: list[NodeSpec], ca_name: str = "lostcargo fleet CA", days: int = DEFAULT_DAYS,
               reuse_ca: bool = True) -> Fleet:
    """A CA (kept if ``out`` already holds one and ``reuse_ca``) and one certificate per node."""
    if not nodes:
        raise ValueError("name at least one node")
    names = [n.name for n in nodes]
    if len(set(names)) != len(names):
        raise ValueError(f"node names repeat: {names}")
    if "ca" in names:
        raise ValueError("'ca' is reserved for the authority's own files")
    out = Path(out)
    ca_cert, ca_key = out / "ca.pem", out / "ca-key.pem"
    if not (reuse_ca and ca_cert.exists() and ca_key.exists()):
        make_ca(out, ca_name, days)
    fleet = Fleet(out, ca_cert, ca_key)
    for node in nodes:
        fleet.nodes[node.name] = make_node(out, node, ca_cert, ca_key, days)
    return fleet


def describe(cert: Path) -> dict[str, str]:
    """Subject, issuer and SANs of a certificate as openssl prints them (for checks and the CLI)."""
    proc = subprocess.run([_openssl(), "x509", "-in", str(cert), "-noout", "-subject", "-issuer", "-ext",
                           "subjectAltName"], capture_output=True, text=True)
    if proc.returncode != 0:
        raise CertError(f"openssl x509 could not read {cert}: {proc.stderr.strip()}")
    lines = [ln.strip() for ln in proc.stdout.splitlines() if ln.strip()]
    info = {"subject": "", "issuer": "", "san": ""}
    for ln in lines:
        if ln.startswith("subject="):
            info["subject"] = ln.partition("=")[2].strip()
        elif ln.startswith("issuer="):
            info["issuer"] = ln.partition("=")[2].strip()
        elif "DNS:" in ln or "IP Address:" in ln:
            info["san"] = ln
    return info


def verify(cert: Path, ca_cert: Path) -> bool:
    """Whether ``cert`` chains to ``ca_cert``."""
    proc = subprocess.run([_openssl(), "verify", "-CAfile", str(ca_cert), str(cert)], capture_output=True, text=True)
    return proc.returncode == 0
