"""The gateway app served by a real uvicorn server on a thread (raw sockets and chunked bodies need one)."""

from __future__ import annotations

import contextlib
import threading
import time

import uvicorn

from services.common.bus import BusOptions
from services.gateway.main import create_app
from services.gateway.state import GatewayState
from tests.conftest import free_port
from tests.gateway.conftest import make_settings


@contextlib.contextmanager
def served(tmp_path, session, **settings):
    """Yields ``(base_url, state)`` while the server runs; settings go to :func:`make_settings`."""
    state = GatewayState.open(make_settings(tmp_path, **settings), BusOptions(connect=[]), session=session)
    port = free_port()
    server = uvicorn.Server(uvicorn.Config(create_app(state=state), host="127.0.0.1", port=port,
                                           log_level="warning", access_log=False, lifespan="on"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + 10
    while not server.started:
        if time.monotonic() > deadline:
            raise RuntimeError("uvicorn did not start")
        time.sleep(0.02)
    try:
        yield f"http://127.0.0.1:{port}", state
    finally:
        server.should_exit = True
        thread.join(timeout=10)
        state.close()
