# syntax=docker/dockerfile:1
# lostcargo, CPU image: every service, the gateway and the embedded router; the UON model inside.
# Build from the repository root:  docker build -f docker/Dockerfile -t lostcargo:cpu .
# Run one process per container:   docker run --rm lostcargo:cpu service stereo --mode client -e tcp/router:7447
FROM python:3.11-slim-bookworm AS build
WORKDIR /src
COPY pyproject.toml README.md ./
COPY proto ./proto
COPY services ./services
# a wheel of our package and its runtime dependencies only (no train / test extras)
RUN pip install --no-cache-dir --prefix=/install .

FROM python:3.11-slim-bookworm
ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    LOSTCARGO_STATE_DIR=/var/lib/lostcargo \
    LOSTCARGO_HEALTHCHECK=tcp:127.0.0.1:7447
RUN groupadd --system --gid 10001 lostcargo \
 && useradd --system --uid 10001 --gid lostcargo --home-dir /var/lib/lostcargo --create-home lostcargo
COPY --from=build /install /usr/local
WORKDIR /opt/lostcargo
# relative model paths resolve from the working directory: models/uon_int8.onnx is the uon default
COPY models/uon_int8.onnx models/uon_int8.onnx
COPY deploy deploy
USER 10001:10001
EXPOSE 7447 8080
# the target is per container (compose sets it): tcp:HOST:PORT, service:NAME or http://.../livez
HEALTHCHECK --interval=15s --timeout=10s --start-period=30s --retries=3 \
  CMD ["python", "-m", "services.deploy.healthcheck"]
ENTRYPOINT ["lostcargo"]
CMD ["router", "--zenoh-config", "deploy/zenoh/router.json5", "--listen", "tcp/0.0.0.0:7447"]
