# lostcargo on one Docker host: the zenoh router and one container per process.
#   docker build -f docker/Dockerfile -t lostcargo:cpu .
#   docker build -f docker/Dockerfile.gpu -t lostcargo:gpu .
#   docker compose -f deploy/compose.yaml up
# The gateway is published on 127.0.0.1:8080 of the host; its API token is written to the
# gateway-state volume (docker compose exec gateway cat /var/lib/lostcargo/api_token).
# Every process is a zenoh client of the router container (LOSTCARGO_* below); to use the official
# router instead, replace the router service's image and command with
#   image: eclipse/zenoh:1.10.2
#   command: ["-c", "/etc/zenoh/router.json5", "--listen", "tcp/0.0.0.0:7447"]
#   volumes: ["./zenoh/router.json5:/etc/zenoh/router.json5:ro"]
name: lostcargo

x-bus: &bus
  LOSTCARGO_MODE: client
  LOSTCARGO_CONNECT: tcp/router:7447
  LOSTCARGO_ZENOH_CONFIG: deploy/zenoh/client.json5
  LOSTCARGO_VEHICLE: ego

x-service: &service
  image: lostcargo:cpu
  restart: on-failure
  read_only: true
  tmpfs: ["/tmp"]
  cap_drop: ["ALL"]
  security_opt: ["no-new-privileges:true"]
  depends_on:
    router:
      condition: service_healthy

services:
  router:
    image: lostcargo:cpu
    restart: on-failure
    read_only: true
    cap_drop: ["ALL"]
    security_opt: ["no-new-privileges:true"]
    command: ["router", "--zenoh-config", "deploy/zenoh/router.json5", "--listen", "tcp/0.0.0.0:7447"]
    environment:
      LOSTCARGO_HEALTHCHECK: tcp:127.0.0.1:7447

  camera:
    <<: *service
    command: ["service", "camera", "--instance", "camera", "--source", "synth", "--loop"]
    environment:
      <<: *bus
      LOSTCARGO_HEALTHCHECK: service:camera
    volumes: ["camera-cache:/var/lib/lostcargo"]

  stereo:
    <<: *service
    command: ["service", "stereo", "--instance", "stereo"]
    environment:
      <<: *bus
      LOSTCARGO_HEALTHCHECK: service:stereo

  fpht:
    <<: *service
    command: ["service", "fpht", "--instance", "fpht"]
    environment:
      <<: *bus
      LOSTCARGO_HEALTHCHECK: service:fpht

  uon:
    <<: *service
    image: lostcargo:gpu
    command: ["service", "uon", "--instance", "uon", "--set", "model_path=\"models/uon.onnx\""]
    environment:
      <<: *bus
      LOSTCARGO_HEALTHCHECK: service:uon
    deploy:
      resources:
        reservations:
          devices:
            - driver: nvidia
              count: 1
              capabilities: [gpu]

  fusion:
    <<: *service
    command: ["service", "fusion", "--instance", "fusion"]
    environment:
      <<: *bus
      LOSTCARGO_HEALTHCHECK: service:fusion

  gateway:
    <<: *service
    command: ["gateway", "--http", "0.0.0.0:8080"]
    environment:
      <<: *bus
      LOSTCARGO_ALLOW_REMOTE: "1"
      LOSTCARGO_HEALTHCHECK: http://127.0.0.1:8080/livez
    ports: ["127.0.0.1:8080:8080"]
    volumes: ["gateway-state:/var/lib/lostcargo"]

volumes:
  camera-cache:
  gateway-state:
