"""A secured site: certificates, credentials and the router's access control.

``generate_certs`` writes, with the ``openssl`` binary, a CA, the router's certificate (its
subject alternative names are the addresses clients dial) and a credentials file with a
random password per role; nothing it writes is ever committed (``.gitignore``).

``access_control`` is the router's ``access_control`` section (Zenoh 1.x: rules, subjects by
username, policies; a deny rule wins over an allow rule; anything unmatched is denied):

=============  ==========================================================================
role           may
=============  ==========================================================================
viewer         query read-only procedures and fetch job results; subscribe; watch liveliness
operator       what a viewer may, and start jobs (``plan``, ``evolve``, ``build``, ...),
               stop the site and call the bridge's link procedures (``send``, ``link``, ...)
service        serve its procedures (queryables, liveliness token), publish events and job
               progress, call any procedure (the evolver runs the planner's ``plan`` job)
fleet, twin    what a service may, and publish robot commands
               (``lt/{site}/@v1/{fleet,twin}/evt/robots/**``): no one else may
=============  ==========================================================================
"""

from __future__ import annotations

import ipaddress
import json
import secrets
import shutil
import subprocess
import tempfile
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

from deploy.contract import declared_procedures
from deploy.sitefile import (
    OPERATOR_ROLE,
    ROLES,
    SERVICE_ROLE,
    SERVICE_ROLES,
    VIEWER_ROLE,
    SiteFile,
)
from proto import keys
from proto.bus import BusSecurity, router_config

CA_DAYS: Final[int] = 3650
CERT_DAYS: Final[int] = 825
"""Validity of the router certificate: the longest many TLS clients accept."""

PASSWORD_BYTES: Final[int] = 24
"""Random bytes per role password (URL-safe base64, so no ``:`` can appear)."""

ROBOT_COMMAND_SERVICES: Final[tuple[str, ...]] = ("fleet", "twin")
"""Services whose ``evt/robots/**`` topics drive robots."""

OPERATOR_PROCEDURES: Final[tuple[tuple[str, str], ...]] = (
    ("site", "down"),
    ("bridge", "send"),
    ("bridge", "link"),
    ("bridge", "dry_run"),
    ("bridge", "resume"),
)
"""(service, procedure) that act on the site or a robot link rather than read: besides every
job procedure, only operators (and services) may call them."""

_ALL_MESSAGES: Final[list[str]] = [
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "declare_queryable",
    "reply",
    "liveliness_token",
    "declare_liveliness_subscriber",
    "liveliness_query",
]


class CertsError(OSError):
    """openssl is missing or failed, or the CA exists already."""


@dataclass(frozen=True)
class CertFiles:
    """What ``generate_certs`` wrote."""

    ca_certificate: Path
    certificate: Path
    private_key: Path
    credentials_file: Path
    role_files: dict[str, Path]


def _openssl(*args: str) -> None:
    exe = shutil.which("openssl")
    if exe is None:
        raise CertsError("the openssl binary is not installed (Debian package openssl)")
    run = subprocess.run([exe, *args], capture_output=True, text=True, timeout=60)
    if run.returncode != 0:
        raise CertsError(f"openssl {args[0]} failed: {run.stderr.strip()[-300:]}")


def _san(names: Iterable[str]) -> str:
    entries: list[str] = []
    for name in dict.fromkeys(names):
        try:
            ipaddress.ip_address(name)
            entries.append(f"IP:{name}")
        except ValueError:
            entries.append(f"DNS:{name}")
    return ",".join(entries)


def generate_certs(
    out: Path, names: Sequence[str], roles: Sequence[str] = ROLES, overwrite: bool = False
) -> CertFiles:
    """A CA, a router certificate valid for ``names`` (addresses or host names) and a random
    password per role, under ``out`` (private keys and credentials readable by the owner
    only)."""
    out.mkdir(parents=True, exist_ok=True)
    files = CertFiles(
        ca_certificate=out / "ca.pem",
        certificate=out / "router.pem",
        private_key=out / "router.key",
        credentials_file=out / "credentials.txt",
        role_files={r: out / f"credentials-{r}.txt" for r in roles},
    )
    if files.ca_certificate.exists() and not overwrite:
        raise CertsError(f"{files.ca_certificate} exists: pass --force to replace the site's CA")
    ec = ("-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes")
    with tempfile.TemporaryDirectory(prefix="lt-certs-") as tmp:
        work = Path(tmp)
        ca_key = out / "ca.key"
        _openssl(
            "req", "-x509", *ec, "-keyout", str(ca_key), "-out", str(files.ca_certificate),
            "-days", str(CA_DAYS), "-subj", "/CN=LatticeTwin site CA",
            "-addext", "basicConstraints=critical,CA:TRUE",
            "-addext", "keyUsage=critical,keyCertSign,cRLSign",
        )  # fmt: skip
        csr = work / "router.csr"
        _openssl(
            "req", *ec, "-keyout", str(files.private_key), "-out", str(csr),
            "-subj", "/CN=latticetwin-router",
        )  # fmt: skip
        ext = work / "ext.cnf"
        ext.write_text(
            f"subjectAltName={_san(names)}\nbasicConstraints=CA:FALSE\n"
            "keyUsage=critical,digitalSignature,keyEncipherment\nextendedKeyUsage=serverAuth\n"
        )
        _openssl(
            "x509", "-req", "-in", str(csr), "-CA", str(files.ca_certificate),
            "-CAkey", str(ca_key), "-CAcreateserial", "-CAserial", str(work / "ca.srl"),
            "-out", str(files.certificate), "-days", str(CERT_DAYS), "-extfile", str(ext),
        )  # fmt: skip
        ca_key.chmod(0o600)
        files.private_key.chmod(0o600)
    passwords = {r: secrets.token_urlsafe(PASSWORD_BYTES) for r in roles}
    _write_secret(files.credentials_file, passwords)
    for role, path in files.role_files.items():
        _write_secret(path, {role: passwords[role]})
    return files


def _write_secret(path: Path, passwords: dict[str, str]) -> None:
    path.touch(mode=0o600, exist_ok=True)
    path.chmod(0o600)
    path.write_text("".join(f"{role}:{pw}\n" for role, pw in passwords.items()))


def router_names(site: SiteFile) -> list[str]:
    """What the router certificate must be valid for: the router host's address, the hosts
    named in its endpoints, and 127.0.0.1 / localhost for clients on the router's machine."""
    names = [site.hosts[site.router.host].address]
    for endpoint in [*site.router.listen, *site.router.endpoints]:
        host = endpoint.split("/", 1)[-1].rsplit(":", 1)[0].strip("[]")
        if host not in ("0.0.0.0", "::"):
            names.append(host)
    return [*dict.fromkeys([*names, "127.0.0.1", "localhost"])]


# -- access control ---------------------------------------------------------------------------


def _rule(
    rule_id: str, permission: str, flows: list[str], messages: list[str], key_exprs: list[str]
) -> dict[str, Any]:
    return {
        "id": rule_id,
        "permission": permission,
        "flows": flows,
        "messages": messages,
        "key_exprs": key_exprs,
    }


def access_control(site: str) -> dict[str, Any]:
    """The router's ``access_control`` section for ``site`` (see the module docstring)."""
    base = f"{keys.ROOT}/{keys.chunk(site, 'site')}/{keys.API_VERSION}"
    everything = [f"{base}/**", f"{base}/{keys.ALIVE}/**"]
    operator_only = sorted(
        {keys.rpc(site, d.procedure.service, d.procedure.name) for d in declared_procedures()
         if d.is_job}
        | {keys.rpc(site, service, name) for service, name in OPERATOR_PROCEDURES}
    )  # fmt: skip
    robot_commands = [f"{keys.evt(site, s, 'robots')}/**" for s in ROBOT_COMMAND_SERVICES]
    observe = ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"]
    serve = ["declare_queryable", "reply", "liveliness_token", "put", "delete"]
    rules = [
        _rule("receive", "allow", ["egress"], _ALL_MESSAGES, everything),
        _rule("observe", "allow", ["ingress"], observe, everything),
        _rule("query", "allow", ["ingress"], ["query"], everything),
        _rule("serve", "allow", ["ingress"], serve, everything),
        _rule("start-jobs", "deny", ["ingress"], ["query"], operator_only),
        _rule("robot-commands", "deny", ["ingress"], ["put", "delete"], robot_commands),
    ]
    services = [SERVICE_ROLE, *dict.fromkeys(SERVICE_ROLES.values())]
    subjects = [{"id": role, "usernames": [role]} for role in ROLES]
    everyone = list(ROLES)
    policies = [
        {"id": "everyone-observes", "rules": ["receive", "observe", "query"], "subjects": everyone},
        {"id": "services-serve", "rules": ["serve"], "subjects": services},
        {"id": "viewers-start-nothing", "rules": ["start-jobs"], "subjects": [VIEWER_ROLE]},
        {
            "id": "only-fleet-commands-robots",
            "rules": ["robot-commands"],
            "subjects": [r for r in everyone if r not in ROBOT_COMMAND_SERVICES],
        },
    ]
    assert OPERATOR_ROLE in everyone
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


def missing_files(security: BusSecurity | None) -> list[Path]:
    """The certificate, key and credentials files a security setting names but that are not
    there (generate them with ``latticetwin certs``)."""
    if security is None:
        return []
    named = [
        security.ca_certificate,
        security.listen_certificate,
        security.listen_private_key,
        security.dictionary_file,
    ]
    return [p for p in named if p is not None and not p.is_file()]


def router_security(site: SiteFile) -> BusSecurity | None:
    """The router's TLS, user dictionary and access control from the site file (None on a
    loopback site without them)."""
    tls, auth = site.router.tls, site.router.auth
    if tls is None and auth is None:
        return None
    return BusSecurity(
        listen_certificate=tls.certificate if tls else None,
        listen_private_key=tls.private_key if tls else None,
        dictionary_file=auth.credentials_file if auth else None,
        access_control=access_control(site.site.name) if auth else None,
    )


def router_config_text(site: SiteFile) -> str:
    """The router's whole Zenoh configuration as JSON5 text (what ``latticetwin up`` opens on
    the router host; a ``zenohd -c`` reads the same file)."""
    config = router_config(site.router.listen, router_security(site)).to_dict()
    header = (
        f"// Generated by `latticetwin router-config` from the {site.site.name} site file.\n"
        "// Paths are relative to the folder the router runs in; the files they name are made\n"
        "// by `latticetwin certs` and never committed.\n"
    )
    return header + json.dumps(config, indent=2) + "\n"
