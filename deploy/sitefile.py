"""Site files (``deploy/sites/*.toml``): which services run on which host of a site.

    [site]            name, data_dir, ray_address (optional: the planner's Ray cluster)
    [router]          host, listen endpoints, connect (what clients dial; default: listen)
    [router.tls]      ca_certificate, certificate, private_key   (paths; from `latticetwin certs`)
    [router.auth]     credentials_file                            (path; role:password lines)
    [hosts.NAME]      address
    [services.NAME]   host, metrics_port, threads, role
    [robots.NAME]     url, token_file or token_env, hardware, calibration_zero_rad (the bridge's)

Relative paths are relative to the working directory the site is started from, as the data
folder always was, except a robot's ``token_file``, which the bridge reads relative to the
site file's folder. Secrets never sit in a site file: only the paths of the files holding them.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any, Final

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from proto import keys
from proto.bus import BusSecurity, read_credentials

SITES_DIR: Final[Path] = Path(__file__).resolve().parent / "sites"
"""The site files shipped with the repository."""

LOCAL_SITE: Final[Path] = SITES_DIR / "local.toml"
"""The single-machine site on loopback: what ``latticetwin up`` runs without ``--site``."""

SERVICE_ROLE: Final[str] = "service"
"""The user every service logs in as, unless the service has a role of its own."""

SERVICE_ROLES: Final[dict[str, str]] = {"fleet": "fleet", "twin": "twin"}
"""Services with a user of their own: the only ones allowed to publish robot commands."""

OPERATOR_ROLE: Final[str] = "operator"
VIEWER_ROLE: Final[str] = "viewer"
ROLES: Final[tuple[str, ...]] = (SERVICE_ROLE, "fleet", "twin", OPERATOR_ROLE, VIEWER_ROLE)
"""Every user of a secured site's router (ARCHITECTURE.md, Scale-out)."""


class SiteFileError(ValueError):
    """A site file that cannot be read, or that names hosts, services or files inconsistently."""


class _Strict(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class SiteSection(_Strict):
    name: str
    data_dir: Path = Path("data")
    ray_address: str | None = None
    """``HOST:PORT`` of the Ray head the planner sends patch training to; absent: local pool."""


class TlsSection(_Strict):
    ca_certificate: Path
    certificate: Path
    private_key: Path


class AuthSection(_Strict):
    credentials_file: Path
    """``role:password`` lines (Zenoh's usrpwd dictionary); the router reads every line."""


class RouterSection(_Strict):
    host: str
    listen: list[str] = Field(min_length=1)
    connect: list[str] | None = None
    """Endpoints clients dial (default: ``listen``; name them when listening on 0.0.0.0)."""
    tls: TlsSection | None = None
    auth: AuthSection | None = None

    @property
    def endpoints(self) -> list[str]:
        return list(self.connect or self.listen)


class HostSection(_Strict):
    address: str


class ServiceSection(_Strict):
    host: str
    metrics_port: int = Field(default=0, ge=0, le=65535)
    """0: any free port (fine on one machine; Prometheus needs a fixed one)."""
    threads: int | None = Field(default=None, ge=1)
    role: str | None = None
    """The user the service logs in as on a secured router (default: ``service_role``)."""


class RobotSection(BaseModel):
    """One robot of the bridge; the bridge validates the rest of its table itself."""

    model_config = ConfigDict(frozen=True, extra="allow")

    url: str
    token_file: Path | None = None
    token_env: str | None = None
    hardware: bool = False
    calibration_zero_rad: list[float] | None = None


class SiteFile(_Strict):
    site: SiteSection
    router: RouterSection
    hosts: dict[str, HostSection]
    services: dict[str, ServiceSection]
    robots: dict[str, RobotSection] = Field(default_factory=dict)

    @model_validator(mode="after")
    def _consistent(self) -> SiteFile:
        keys.chunk(self.site.name, "site")
        if self.router.host not in self.hosts:
            raise ValueError(f"router.host {self.router.host!r} is not in [hosts]")
        for name, service in self.services.items():
            if name not in keys.SERVICES:
                raise ValueError(f"[services.{name}] is not a service of {list(keys.SERVICES)}")
            if service.host not in self.hosts:
                raise ValueError(f"services.{name}.host {service.host!r} is not in [hosts]")
            if service.role is not None and service.role not in ROLES:
                raise ValueError(f"services.{name}.role must be one of {list(ROLES)}")
        secure = [e for e in self.router.listen if not e.startswith("tcp/127.")]
        if secure and (self.router.tls is None or self.router.auth is None):
            raise ValueError(
                f"router endpoints beyond loopback {secure} need [router.tls] and [router.auth]"
            )
        if self.router.tls is not None and any(
            not e.startswith("tls/") for e in self.router.listen
        ):
            raise ValueError("with [router.tls] every router.listen endpoint is tls/...")
        return self

    # -- what a host runs -----------------------------------------------------------------------

    def services_on(self, host: str) -> list[str]:
        """The services placed on ``host``, in pipeline order."""
        self.require_host(host)
        return [s for s in keys.SERVICES if s in self.services and self.services[s].host == host]

    def require_host(self, host: str) -> None:
        if host not in self.hosts:
            raise SiteFileError(f"no host {host!r} in the site file; hosts: {sorted(self.hosts)}")

    def default_host(self) -> str:
        """The host to start when none is named: the only one there is."""
        if len(self.hosts) != 1:
            raise SiteFileError(f"the site has hosts {sorted(self.hosts)}: name one with --host")
        return next(iter(self.hosts))

    def role_of(self, service: str) -> str:
        section = self.services.get(service)
        if section is not None and section.role is not None:
            return section.role
        return SERVICE_ROLES.get(service, SERVICE_ROLE)

    @property
    def secured(self) -> bool:
        return self.router.auth is not None

    def client_security(self, role: str) -> BusSecurity | None:
        """What a client logging in as ``role`` needs (None on a loopback site)."""
        ca = self.router.tls.ca_certificate if self.router.tls is not None else None
        if self.router.auth is None:
            return BusSecurity(ca_certificate=ca) if ca is not None else None
        password = read_credentials(self.router.auth.credentials_file, role)
        return BusSecurity(ca_certificate=ca, user=role, password=password)


def load_site(path: Path) -> SiteFile:
    """Read and check a site file; SiteFileError with the file's name on any problem."""
    try:
        raw: dict[str, Any] = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise SiteFileError(f"cannot read the site file {path}: {exc}") from exc
    try:
        return SiteFile.model_validate(raw)
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(p) for p in first["loc"]) or "(top level)"
        raise SiteFileError(f"{path}: {where}: {first['msg']}") from exc
