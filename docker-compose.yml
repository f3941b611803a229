# The himm stack for real deployments: a zenoh router and the five services, one
# image for all of them (deploy/Dockerfile). `himm up` runs the same services with
# the same commands and settings as local processes (tests/stack/test_compose.py
# checks that the two agree).
#
#   himm secure init --dir deploy/secrets --host <router's name or address> --owner 10001
#   docker compose up --build
#
# The bus is mutual TLS with access control: every process has its own certificate in
# deploy/secrets (mounted read-only at /secrets); zenohd reads router.json5 there (TLS,
# client certificates required, the ACL). REST API and docs: http://localhost:8080/docs,
# writes with the token in deploy/secrets/api-token. Remote monitors attach to port 7447
# with the monitor identity: himm monitor --connect tls/HOST:7447 --identity deploy/secrets/monitor.
# The archive in PostgreSQL instead of SQLite (several archive processes, one database):
#   HIMM_DB_PASSWORD=... docker compose --profile postgres up --build --scale archive=0
# Robots that keep going without the fleet (each robot's router, gateways, mapper and
# planner on its own computer, meshed to the fleet's router): deploy/compose.robot.yml on
# each robot, deploy/compose.fleet.yml on the fleet's machine (README: Deployment).
name: himm

x-himm-service: &himm-service
  image: himm:latest
  build:
    context: .
    dockerfile: deploy/Dockerfile
  restart: unless-stopped
  depends_on:
    zenohd:
      condition: service_started
  volumes: &secrets
    - ./deploy/secrets:/secrets:ro

services:
  zenohd:
    # Pinned to the zenoh version of the Python services (eclipse-zenoh 1.10.2).
    image: eclipse/zenoh:1.10.2
    command: ["-c", "/secrets/router.json5"]
    volumes: *secrets
    ports:
      - "7447:7447"
    restart: unless-stopped

  archive:
    <<: *himm-service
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
      - ./deploy/secrets:/secrets:ro
    ports:
      - "8080:8080"
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8080/healthz', timeout=3)"]
      interval: 10s
      timeout: 5s
      retries: 3

  mapper:
    <<: *himm-service
    command: ["himm", "service", "mapper"]
    environment:
      HIMM_ZENOH_MODE: client
      HIMM_ZENOH_CONNECT: tls/zenohd:7447
      HIMM_ZENOH_IDENTITY: /secrets/mapper
      HIMM_ROBOTS: ${HIMM_ROBOTS:-r1}
    healthcheck: &alive
      test: ["CMD", "himm", "health", "mapper"]
      interval: 10s
      timeout: 5s
      retries: 3

  planner:
    <<: *himm-service
    command: ["himm", "service", "planner"]
    environment:
      HIMM_ZENOH_MODE: client
      HIMM_ZENOH_CONNECT: tls/zenohd:7447
      HIMM_ZENOH_IDENTITY: /secrets/planner
      HIMM_ROBOTS: ${HIMM_ROBOTS:-r1}
      HIMM_PLANNER: ${HIMM_PLANNER:-vfh+}
      HIMM_GOAL_X_M: ${HIMM_GOAL_X_M:-3.0}
      HIMM_GOAL_Y_M: ${HIMM_GOAL_Y_M:-9.0}
    healthcheck:
      <<: *alive
      test: ["CMD", "himm", "health", "planner"]

  drive-gateway:
    <<: *himm-service
    command: ["himm", "service", "drive-gateway"]
    environment:
      HIMM_ZENOH_MODE: client
      HIMM_ZENOH_CONNECT: tls/zenohd:7447
      HIMM_ZENOH_IDENTITY: /secrets/drive-gateway
      HIMM_ROBOTS: ${HIMM_ROBOTS:-r1}
      HIMM_BACKEND: sim
      HIMM_COURSE: ${HIMM_COURSE:-fig4}
      HIMM_SEED: ${HIMM_SEED:-0}
    healthcheck:
      <<: *alive
      test: ["CMD", "himm", "health", "drive-gateway"]

  sonar-gateway:
    <<: *himm-service
    command: ["himm", "service", "sonar-gateway"]
    environment:
      HIMM_ZENOH_MODE: client
      HIMM_ZENOH_CONNECT: tls/zenohd:7447
      HIMM_ZENOH_IDENTITY: /secrets/sonar-gateway
      HIMM_ROBOTS: ${HIMM_ROBOTS:-r1}
      HIMM_BACKEND: sim
      HIMM_COURSE: ${HIMM_COURSE:-fig4}
      HIMM_SEED: ${HIMM_SEED:-0}
    healthcheck:
      <<: *alive
      test: ["CMD", "himm", "health", "sonar-gateway"]

  foxglove:
    # Optional (docker compose --profile viz up): the bus in Foxglove, ws://HOST:8765.
    <<: *himm-service
    profiles: ["viz"]
    command: ["himm", "foxglove", "--host", "0.0.0.0", "--port", "8765"]
    environment:
      HIMM_ZENOH_MODE: client
      HIMM_ZENOH_CONNECT: tls/zenohd:7447
      HIMM_ZENOH_IDENTITY: /secrets/monitor
    ports:
      - "8765:8765"

  ros2:
    # Optional (docker compose --profile ros2 up): the stack to ROS 2 over DDS, on the
    # host's network (DDS discovery is multicast on the LAN); zenohd is reached on the
    # port it publishes on the host. ROS_DOMAIN_ID as the ROS 2 system uses.
    <<: *himm-service
    profiles: ["ros2"]
    command: ["himm", "service", "ros2"]
    network_mode: host
    extra_hosts:
      - "zenohd:127.0.0.1"
    environment:
      HIMM_ZENOH_MODE: client
      HIMM_ZENOH_CONNECT: tls/zenohd:7447
      HIMM_ZENOH_IDENTITY: /secrets/ros2
      HIMM_ROBOTS: ${HIMM_ROBOTS:-r1}
      ROS_DOMAIN_ID: ${ROS_DOMAIN_ID:-0}
    healthcheck:
      test: ["CMD", "himm", "health", "ros2"]
      interval: 10s
      timeout: 5s
      retries: 3

  postgres:
    # Optional (docker compose --profile postgres up): the archive in PostgreSQL, where
    # several archive processes share one database (archive-postgres below). The
    # password comes from HIMM_DB_PASSWORD in the shell or an .env file, never this file.
    image: postgres:15
    profiles: ["postgres"]
    environment:
      POSTGRES_USER: himm
      POSTGRES_DB: himm
      POSTGRES_PASSWORD: ${HIMM_DB_PASSWORD:?set HIMM_DB_PASSWORD for the postgres profile}
    volumes:
      - postgres-data:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "himm", "-d", "himm"]
      interval: 5s
      timeout: 5s
      retries: 12
    restart: unless-stopped

  archive-postgres:
    # The archive on the postgres service, on host ports 8081-8082 (two of them:
    # docker compose --profile postgres up --scale archive=0 --scale archive-postgres=2).
    <<: *himm-service
    profiles: ["postgres"]
    command: ["himm", "service", "archive"]
    depends_on:
      zenohd:
        condition: service_started
      postgres:
        condition: service_healthy
    environment:
      HIMM_ZENOH_MODE: client
      HIMM_ZENOH_CONNECT: tls/zenohd:7447
      HIMM_ZENOH_IDENTITY: /secrets/archive
      HIMM_DATA_DIR: /data
      HIMM_HTTP_HOST: 0.0.0.0
      HIMM_HTTP_PORT: "8080"
      HIMM_API_TOKEN_FILE: /secrets/api-token
      HIMM_DATABASE_URL: postgresql://himm:${HIMM_DB_PASSWORD:?set HIMM_DB_PASSWORD for the postgres profile}@postgres:5432/himm
    ports:
      - "8081-8082:8080"
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8080/healthz', timeout=3)"]
      interval: 10s
      timeout: 5s
      retries: 3

volumes:
  archive-data:
  postgres-data:
