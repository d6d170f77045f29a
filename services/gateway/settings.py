"""Gateway settings: environment (``LOSTCARGO_`` prefix) over defaults; the CLI overrides both.

The zenoh side (``LOSTCARGO_CONNECT``, ``LOSTCARGO_VEHICLE``, ...) is read by ``services.common.bus``
like in every other process, not here.
"""

from __future__ import annotations

import ipaddress
from functools import lru_cache
from pathlib import Path

from pydantic import Field, SecretStr, field_validator, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from proto.streams import GATEWAY_HOST, GATEWAY_PORT
from services.common.paths import REPO_ROOT, state_dir


def default_state_dir() -> Path:
    """The node's state dir (``$LOSTCARGO_STATE_DIR``, ``$XDG_STATE_HOME/lostcargo``, ``~/.local/state/lostcargo``)."""
    return state_dir()


class GatewaySettings(BaseSettings):
    # hide_input_in_errors: a refused value (the token above all) never reaches an error message
    model_config = SettingsConfigDict(env_prefix="LOSTCARGO_", extra="ignore", hide_input_in_errors=True)

    http_host: str = Field(GATEWAY_HOST, description="address the HTTP server binds to")
    http_port: int = Field(GATEWAY_PORT, ge=0, le=65535, description="HTTP port (0 = any free one)")
    allow_remote: bool = Field(False, description="permit binding to a non-loopback address")
    api_token: SecretStr | None = Field(None, description="bearer token for writes; generated into the state dir if unset")
    state_dir: Path = Field(default_factory=default_state_dir, description="SQLite config store and token file live here")
    ack_timeout_s: float = Field(3.0, gt=0.0, le=60.0, description="how long a PATCH waits for acknowledgements")
    required_services: list[str] | None = Field(
        None, description="services /readyz waits for (default: every required process of this build)")
    extra_services: dict[str, str] = Field(
        default_factory=dict, description="more configurable services, name -> 'module:Class' of a Service")
    status_stale_s: float = Field(3.0, gt=0.0, description="a status older than this marks its instance down")
    frames_stale_s: float = Field(3.0, gt=0.0, description="/readyz wants a fused frame at most this old")
    forget_down_s: float = Field(60.0, gt=0.0, description="instances down this long leave /status")
    frame_buffer: int = Field(8, ge=1, le=64, description="camera frames kept for the live view")
    preview_idle_s: float = Field(10.0, gt=0.0, le=3600.0,
                                  description="camera frames are received only until this long after the live "
                                              "view last asked for one")
    max_body_bytes: int = Field(64 * 1024, ge=1024, le=16 * 1024 * 1024,
                                description="largest request body; larger ones get 413 (chunked ones too)")
    max_connections: int = Field(256, ge=1, le=65536,
                                 description="requests in flight at once (open /stream viewers count); "
                                             "more get 503 with Retry-After")
    auth_failures_max: int = Field(5, ge=1, le=1000,
                                   description="failed authentications per client within auth_window_s before "
                                               "its writes get 429")
    auth_window_s: float = Field(60.0, gt=0.0, le=86400.0, description="window of the failed-auth limit, s")
    model_dirs: list[Path] = Field(
        default_factory=lambda: [REPO_ROOT / "models"],
        description="directories a model_path set through PATCH /config must resolve into (symlinks followed)")
    cpu_nice: int = Field(10, ge=0, le=19,
                          description="niceness the gateway process adds to itself, so that under load the "
                                      "pipeline's processes get the CPU first")

    @field_validator("api_token")
    @classmethod
    def _token_strength(cls, v: SecretStr | None) -> SecretStr | None:
        if v is not None and len(v.get_secret_value()) < 16:
            raise ValueError("LOSTCARGO_API_TOKEN must hold at least 16 characters")
        return v

    @model_validator(mode="after")
    def _loopback_unless_allowed(self) -> "GatewaySettings":
        if not self.allow_remote and not _is_loopback(self.http_host):
            raise ValueError(f"http_host {self.http_host!r} is not a loopback address; "
                             "set LOSTCARGO_ALLOW_REMOTE=1 to expose the gateway")
        return self

    @property
    def db_path(self) -> Path:
        return self.state_dir / "gateway.sqlite"

    @property
    def token_path(self) -> Path:
        return self.state_dir / "api_token"


def _is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


@lru_cache
def get_settings() -> GatewaySettings:
    return GatewaySettings()
