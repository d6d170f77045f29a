"""Named dependencies of the routes; tests swap them with ``app.dependency_overrides``."""

from __future__ import annotations

import hmac
from typing import Annotated

from fastapi import Depends, HTTPException, Request, status
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from services.gateway.configurator import ConfigManager
from services.gateway.observer import BusObserver
from services.gateway.state import GatewayState

_bearer = HTTPBearer(auto_error=False, description="the API token (LOSTCARGO_API_TOKEN or the token file)")


def get_state(request: Request) -> GatewayState:
    return request.app.state.gateway


StateDep = Annotated[GatewayState, Depends(get_state)]


def get_observer(state: StateDep) -> BusObserver:
    return state.observer


def get_configs(state: StateDep) -> ConfigManager:
    return state.configs


ObserverDep = Annotated[BusObserver, Depends(get_observer)]
ConfigsDep = Annotated[ConfigManager, Depends(get_configs)]


def require_token(state: StateDep,
                  creds: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)]) -> None:
    """Writes need ``Authorization: Bearer <token>``; compared in constant time."""
    if creds is None or creds.scheme.lower() != "bearer":
        raise HTTPException(status.HTTP_401_UNAUTHORIZED, "missing bearer token",
                            headers={"WWW-Authenticate": "Bearer"})
    if not hmac.compare_digest(creds.credentials.encode(), state.token.encode()):
        raise HTTPException(status.HTTP_401_UNAUTHORIZED, "invalid bearer token",
                            headers={"WWW-Authenticate": "Bearer"})


WriterDep = Annotated[None, Depends(require_token)]
