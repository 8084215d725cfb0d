# The radiosity server and a one-shot client demo that solves the Cornell box through it
# and writes docker/out/cornell.png and cornell.csv.
#   mkdir -p docker/out
#   RADIOSITY_UID=$(id -u) RADIOSITY_GID=$(id -g) docker compose -f docker/compose.yaml up --build
# The demo starts once the server's health check passes and exits when its solve is done;
# the server keeps running (stop it with `docker compose -f docker/compose.yaml down`).
services:
  server:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    image: radiosity:latest
    command: ["radiosity-server", "--listen", "0.0.0.0:50051", "--log-level", "info"]
    ports:
      - "50051:50051"
    stop_grace_period: 10s

  demo:
    image: radiosity:latest
    depends_on:
      server:
        condition: service_healthy
    # Files in docker/out belong to whoever runs compose (see above), not to uid 10001.
    user: "${RADIOSITY_UID:-10001}:${RADIOSITY_GID:-10001}"
    environment:
      RADIOSITY_SERVER: "server:50051"
    command: ["radiosity", "solve", "builtin:cornell", "--max-edge", "0.02",
              "--paths", "10000000", "--server", "server:50051",
              "--csv", "/out/cornell.csv", "--png", "/out/cornell.png"]
    volumes:
      - ./out:/out
    healthcheck:
      disable: true  # the image's check is for the server
    restart: "no"
