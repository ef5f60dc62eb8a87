# Test override: this machine has no registry, so eclipse/zenoh cannot be pulled; the
# router becomes the project's own image running `swarm router` (the same Zenoh router,
# opened from Python). Everything else is docker-compose.yml unchanged.
#
#   docker compose -f docker-compose.yml -f docker-compose.test.yml up -d
services:
  router:
    image: ${SWARM_IMAGE:-swarm:latest}
    build:
      context: .
      args:
        BASE_IMAGE: ${SWARM_BASE_IMAGE:-python:3.11-slim}
    command: ["router", "--listen", "tcp/0.0.0.0:7447"]
    healthcheck:
      # No wget in this image: a TCP connect to the listener is the readiness signal.
      test: ["CMD", "python", "-c", "import socket; socket.create_connection(('127.0.0.1', 7447), 1).close()"]
