# The fleet's machine in a split deployment (README: Deployment): the zenoh router the
# robots' routers connect to, and the archive (REST API, console). The same commands
# and settings as `himm up --role fleet` (tests/stack/test_compose_split.py).
#
#   himm secure split --dir deploy/secrets --fleet-host FLEET --robot r1 --robot r2 --owner 10001
#   docker compose -f deploy/compose.fleet.yml up --build
#
# zenohd reads deploy/secrets/fleet/router.json5: it listens on 7447 (published: the
# robots connect there) with mutual TLS; its access control has each robot's router
# (router.<id>) with the rights of that robot's services, for that robot only. Copy
# deploy/secrets/robot-<id> (no CA key in it) to each robot's computer.
name: himm-fleet

services:
  zenohd:
    image: eclipse/zenoh:1.10.2
    command: ["-c", "/secrets/router.json5"]
    volumes: &secrets
      - ./secrets/fleet:/secrets:ro
    ports:
      - "7447:7447"
    restart: unless-stopped

  archive:
    image: himm:latest
    build:
      context: ..
      dockerfile: deploy/Dockerfile
    restart: unless-stopped
    depends_on:
      zenohd:
        condition: service_started
    command: ["himm", "service", "archive"]
    environment:
      HIMM_ZENOH_MODE: client
      HIMM_ZENOH_CONNECT: tls/zenohd:7447
      HIMM_ZENOH_IDENTITY: /secrets/archive
      HIMM_DATA_DIR: /data
      HIMM_HTTP_HOST: 0.0.0.0
      HIMM_HTTP_PORT: "8080"
      HIMM_API_TOKEN_FILE: /secrets/api-token
    volumes:
      - archive-data:/data
      - ./secrets/fleet:/secrets:ro
    ports:
      - "8080:8080"
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8080/healthz', timeout=3)"]
      interval: 10s
      timeout: 5s
      retries: 3

volumes:
  archive-data:
