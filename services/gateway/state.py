"""Everything a running gateway holds: settings, token, bus session, observer, config store and manager."""

from __future__ import annotations

import logging
from dataclasses import dataclass

import zenoh

from services.common.bus import BusOptions, open_session
from services.gateway.configurator import ConfigManager
from services.gateway.observer import BusObserver
from services.gateway.settings import GatewaySettings
from services.gateway.store import ConfigStore
from services.gateway.token import resolve_token

log = logging.getLogger(__name__)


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

    @classmethod
    def open(cls, settings: GatewaySettings, bus: BusOptions, session: zenoh.Session | None = None) -> "GatewayState":
        env_token = settings.api_token.get_secret_value() if settings.api_token else None
        token, source = resolve_token(env_token, settings.token_path)
        own = session is None
        session = session or open_session(bus)
        store = ConfigStore(settings.db_path)
        observer = BusObserver(session, bus.vehicle, status_stale_s=settings.status_stale_s,
                               forget_down_s=settings.forget_down_s, frame_buffer=settings.frame_buffer)
        configs = ConfigManager(session, bus.vehicle, store, observer, ack_timeout_s=settings.ack_timeout_s,
                                extra_services=settings.extra_services)
        state = cls(settings, token, source, session, observer, store, configs, bus.vehicle, own)
        configs.start()  # before the observer, so the history of liveliness tokens reaches it
        observer.start()
        log.info("gateway on the bus as %s (vehicle %s); config store %s; API token from %s",
                 observer.instance, bus.vehicle, settings.db_path, source)
        return state

    def close(self) -> None:
        self.observer.close()
        self.configs.close()
        self.store.close()
        if self.own_session:
            self.session.close()
