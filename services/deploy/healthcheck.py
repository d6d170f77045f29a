"""Container / unit health check: exit 0 when the target is healthy, 1 otherwise (one line says why).

``python -m services.deploy.healthcheck [TARGET]`` with TARGET (or ``$LOSTCARGO_HEALTHCHECK``):

- ``http://HOST:PORT/PATH``  — the gateway: a 2xx answer (e.g. ``http://127.0.0.1:8080/livez``);
- ``service:NAME``           — a lostcargo service: its liveliness token is on the bus (the bus is
  reached with the process's own ``LOSTCARGO_*`` environment, so the check sees what it sees);
- ``tcp:HOST:PORT``          — a router: its port accepts connections.
"""

from __future__ import annotations

import os
import socket
import sys
import urllib.error
import urllib.request

ENV = "LOSTCARGO_HEALTHCHECK"


def check_http(url: str, timeout_s: float = 3.0) -> tuple[bool, str]:
    try:
        with urllib.request.urlopen(url, timeout=timeout_s) as resp:
            return 200 <= resp.status < 300, f"{url}: HTTP {resp.status}"
    except urllib.error.HTTPError as exc:
        return False, f"{url}: HTTP {exc.code}"
    except OSError as exc:
        return False, f"{url}: {exc}"


def check_tcp(host: str, port: int, timeout_s: float = 2.0) -> tuple[bool, str]:
    try:
        socket.create_connection((host, port), timeout=timeout_s).close()
        return True, f"{host}:{port} accepts connections"
    except OSError as exc:
        return False, f"{host}:{port}: {exc}"


def check_service(name: str, timeout_s: float = 3.0) -> tuple[bool, str]:
    from proto import streams
    from services.common.bus import open_session, options_from_args

    opts = options_from_args(None)
    opts.listen = []  # a short-lived checker needs no listener
    session = open_session(opts)
    try:
        replies = session.liveliness().get(streams.pattern(opts.vehicle, "alive", service=name), timeout=timeout_s)
        instances = [str(r.ok.key_expr).rsplit("/", 1)[-1] for r in replies if r.ok is not None]
    finally:
        session.close()
    if instances:
        return True, f"{name} alive: {', '.join(sorted(instances))}"
    return False, f"no liveliness token of {name} on the bus"


def check(target: str) -> tuple[bool, str]:
    if target.startswith(("http://", "https://")):
        return check_http(target)
    kind, _, rest = target.partition(":")
    if kind == "service" and rest:
        return check_service(rest)
    if kind == "tcp" and rest:
        host, _, port = rest.rpartition(":")
        if host and port.isdigit():
            return check_tcp(host, int(port))
    raise ValueError(f"health check target {target!r}: expected http://..., service:NAME or tcp:HOST:PORT")


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    target = argv[0] if argv else os.environ.get(ENV, "")
    if not target:
        print(f"no health check target: pass one or set {ENV}", file=sys.stderr)
        return 1
    try:
        ok, why = check(target)
    except ValueError as exc:
        print(str(exc), file=sys.stderr)
        return 1
    print(("healthy: " if ok else "unhealthy: ") + why)
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
