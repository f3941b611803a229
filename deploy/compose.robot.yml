# A robot's own computer in a split deployment (README: Deployment): its zenoh router,
# meshed to the fleet's router, and the services that keep it mapping and avoiding
# obstacles when the fleet is out of reach: mapper, planner, the drive and sonar gateways.
# The same commands and settings as `himm up --role robot` (tests/stack/test_compose_split.py).
#
# On the fleet's machine:  himm secure split --dir deploy/secrets --fleet-host FLEET --robot r1 --owner 10001
# copy deploy/secrets/robot-r1 to this computer's deploy/secrets/robot-r1, then here:
#   HIMM_ROBOT_SECRETS=./secrets/robot-r1 docker compose -f deploy/compose.robot.yml up --build
#
# zenohd reads router.json5 of that folder: it listens for this computer's services and
# connects to tls/FLEET:7447 (mutual TLS; each router's access control knows the other's
# certificate and gives it the rights of the services behind it). The simulated backends
# stand in for the hardware: HIMM_BACKEND=serial (or ros2) on a real robot.
name: himm-robot

x-himm-service: &himm-service
  image: himm:latest
  build:
    context: ..
    dockerfile: deploy/Dockerfile
  restart: unless-stopped
  depends_on:
    zenohd:
      condition: service_started
  volumes: &secrets
    - ${HIMM_ROBOT_SECRETS:-./secrets/robot-r1}:/secrets:ro

services:
  zenohd:
    image: eclipse/zenoh:1.10.2
    command: ["-c", "/secrets/router.json5"]
    volumes: *secrets
    restart: unless-stopped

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
