"""Everything a running gateway holds: settings, token, bus session, observer, config store and manager,
the request guard's limits and the prepared bodies of the hot read endpoints."""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import zenoh

from services.common.bus import BusOptions, open_session
from services.gateway.configurator import ConfigManager
from services.gateway.guard import AuthThrottle, GuardStats, Limits
from services.gateway.observer import BusObserver
from services.gateway.prepared import Prepared
from services.gateway.settings import GatewaySettings
from services.gateway.store import ConfigStore
from services.gateway.token import resolve_token

log = logging.getLogger(__name__)

# /status: re-encoded at most every 0.1 s while updates stream in, and at least every 0.25 s so an
# instance whose status stopped turns down in time (its liveliness token leaving bumps the version)
STATUS_MIN_AGE_S, STATUS_MAX_AGE_S = 0.1, 0.25
CONFIG_MAX_AGE_S = 10.0


@dataclass
class GatewayState:
    settings: GatewaySettings
    token: str
    token_source: str
    session: zenoh.Session
    observer: BusObserver
    store: ConfigStore
    configs: ConfigManager
    vehicle: str
    own_session: bool = True
    guard_stats: GuardStats = field(default_factory=GuardStats)
    limits: Limits | None = None
    status_body: Prepared | None = None
    config_body: Prepared | None = None

    def __post_init__(self) -> None:
        s = self.settings
        obs, cfg = self.observer, self.configs
        self.status_body = Prepared(self.status_view, lambda: obs.version, min_age_s=STATUS_MIN_AGE_S,
                                    max_age_s=STATUS_MAX_AGE_S)
        self.config_body = Prepared(self.config_view, lambda: (obs.config_epoch, cfg.epoch),
                                    max_age_s=CONFIG_MAX_AGE_S)
        config_body = self.config_body
        # answered by the guard itself; /config only when no bus query is needed to build it
        prepared = {"/status": self.status_body.get, "/detections/latest": lambda: obs.latest_fused_json,
                    "/config": lambda: config_body.get() if config_body.fresh() else None}
        self.limits = Limits(self.token, s.max_body_bytes, s.max_connections,
                             AuthThrottle(s.auth_failures_max, s.auth_window_s), self.guard_stats, prepared)

    @classmethod
    def open(cls, settings: GatewaySettings, bus: BusOptions, session: zenoh.Session | None = None) -> "GatewayState":
        env_token = settings.api_token.get_secret_value() if settings.api_token else None
        token, source = resolve_token(env_token, settings.token_path)
        own = session is None
        session = session or open_session(bus)
        store = ConfigStore(settings.db_path)
        observer = BusObserver(session, bus.vehicle, status_stale_s=settings.status_stale_s,
                               forget_down_s=settings.forget_down_s, frame_buffer=settings.frame_buffer,
                               preview_idle_s=settings.preview_idle_s)
        configs = ConfigManager(session, bus.vehicle, store, observer, ack_timeout_s=settings.ack_timeout_s,
                                extra_services=settings.extra_services, model_dirs=settings.model_dirs)
        state = cls(settings, token, source, session, observer, store, configs, bus.vehicle, own)
        configs.start()  # before the observer, so the history of liveliness tokens reaches it
        observer.start()
        log.info("gateway on the bus as %s (vehicle %s); config store %s; API token from %s",
                 observer.instance, bus.vehicle, settings.db_path, source)
        return state

    # ---- what the prepared bodies show -------------------------------------------------------------
    def status_view(self) -> dict:
        """/status; ``stamp_ns`` is when it was built: ages inside are as of then."""
        obs = self.observer
        return {"stamp_ns": time.time_ns(), "services": obs.services(), "instances": obs.instances(),
                "pipeline": obs.pipeline()}

    def config_view(self) -> dict:
        return {"services": {name: self.configs.current(name) for name in self.configs.services()}}

    def close(self) -> None:
        self.observer.close()
        self.configs.close()
        self.store.close()
        if self.own_session:
            self.session.close()
