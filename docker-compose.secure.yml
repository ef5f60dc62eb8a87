# The swarm with mutual TLS and access control on the bus: an override of docker-compose.yml.
#
#   swarm credentials init ./credentials --uavs 3 --config-root /credentials   # once; or:
#   mkdir credentials && docker run --rm -u "$(id -u):$(id -g)" -v "$PWD/credentials:/credentials" \
#       swarm:latest credentials init /credentials --uavs 3
#   export SWARM_UID=$(id -u) SWARM_GID=$(id -g)
#   docker compose -f docker-compose.yml -f docker-compose.secure.yml up -d
#   docker compose -f docker-compose.yml -f docker-compose.secure.yml logs -f plant
#
# Every process is a Zenoh client of the router over tls/, with a certificate of its own role
# (router, plant, recorder, uav-1 .. uav-N: the certificate's common name), and the router
# lets through only what that role may send and receive (default deny). Each service mounts,
# read-only, the CA certificate and its own role's directory, nothing else: no container
# holds the CA's key, nor another role's key.
#
# The keys are 0600, owned by whoever made them: every service runs as SWARM_UID:SWARM_GID
# (default 1000:1000, the image's user), which must be that owner.
#
# Followers: one service per UAV (follower-2, follower-3 for the paper scenario's 3 UAVs).
# `--scale` cannot work here: the replicas of a service share one definition, so they would
# share one certificate, while the router lets UAV k publish only under uav/k. More UAVs:
# `credentials init --uavs N`, SWARM_MIN_AGENTS=N, and a follower-k service per extra UAV
# (copy follower-3, replace 3 by k).
#
# Many hosts: host A publishes the router (SWARM_ROUTER_PUBLISH=0.0.0.0:7447) and runs
# router recorder plant leader; its router certificate names the address host B dials
# (`credentials init ... --host host-a`; `router` is always named). Host B gets ca.pem and the uav-k
# directories of its followers (never ca-key.pem) and runs
#   SWARM_CONNECT=tls/host-a:7447 docker compose -f docker-compose.yml \
#       -f docker-compose.secure.yml up -d --no-deps follower-2 follower-3
#
# Profile "official-router": eclipse/zenoh (zenohd) with the router's zenoh.json5 instead of
# `swarm router`, reached as zenohd (its certificate must name it: --host zenohd; zenohd
# reads the file's paths as written: --config-root /credentials); `router` stays up, idle:
#   SWARM_CONNECT=tls/zenohd:7447 docker compose ... --profile official-router up -d

x-agent: &agent
  image: ${SWARM_IMAGE:-swarm:latest}
  build:
    context: .
    args:
      BASE_IMAGE: ${SWARM_BASE_IMAGE:-python:3.11-slim}
  init: true
  user: "${SWARM_UID:-1000}:${SWARM_GID:-1000}"
  # docker-compose.yml's environment of every swarm process, over tls/ and as a client.
  environment: &secure-env
    SWARM_CONNECT: ${SWARM_CONNECT:-tls/router:7447}
    SWARM_RUN_ID: ${SWARM_RUN_ID:-compose}
    SWARM_SCENARIO: ${SWARM_SCENARIO:-paper}
    SWARM_REALTIME: ${SWARM_REALTIME:-0}
    SWARM_SPEED: ${SWARM_SPEED:-1}
    # Client, always: a peer would open direct links to the others, around the router and
    # its access control.
    SWARM_ZENOH_MODE: client
  depends_on:
    router:
      condition: service_healthy
    plant:
      condition: service_started
  restart: on-failure

services:
  router:
    # The project's image: `swarm router`, the Zenoh router of zenoh-python (the same code
    # as zenohd), with the router role's config: tls/ only, mTLS, access control.
    image: ${SWARM_IMAGE:-swarm:latest}
    build:
      context: .
      args:
        BASE_IMAGE: ${SWARM_BASE_IMAGE:-python:3.11-slim}
    user: "${SWARM_UID:-1000}:${SWARM_GID:-1000}"
    # --listen: on IPv4 explicitly (a container's IPv6 may be off).
    command:
      - router
      - --credentials=/credentials
      - --credentials-role=router
      - --listen=tls/0.0.0.0:7447
    volumes:
      - ${SWARM_CREDENTIALS:-./credentials}/ca.pem:/credentials/ca.pem:ro
      - ${SWARM_CREDENTIALS:-./credentials}/router:/credentials/router:ro
    healthcheck:
      # A TCP connect to the listener (no TLS handshake: the check has no certificate).
      test: ["CMD", "python", "-c", "import socket; socket.create_connection(('127.0.0.1', 7447), 1).close()"]

  recorder:
    command: ["record", "--out", "/recordings", "--credentials=/credentials", "--credentials-role=recorder"]
    environment:
      <<: *secure-env
      SWARM_RERUN_URL: ${SWARM_RERUN_URL:-}
    volumes:
      - ${SWARM_CREDENTIALS:-./credentials}/ca.pem:/credentials/ca.pem:ro
      - ${SWARM_CREDENTIALS:-./credentials}/recorder:/credentials/recorder:ro

  plant:
    user: "${SWARM_UID:-1000}:${SWARM_GID:-1000}"
    command: ["plant", "--credentials=/credentials", "--credentials-role=plant"]
    environment:
      <<: *secure-env
      SWARM_MIN_AGENTS: ${SWARM_MIN_AGENTS:-}
    volumes:
      - ${SWARM_CREDENTIALS:-./credentials}/ca.pem:/credentials/ca.pem:ro
      - ${SWARM_CREDENTIALS:-./credentials}/plant:/credentials/plant:ro

  leader:
    user: "${SWARM_UID:-1000}:${SWARM_GID:-1000}"
    command: ["agent", "--role=leader", "--credentials=/credentials", "--credentials-role=uav-1"]
    environment: *secure-env
    volumes:
      - ${SWARM_CREDENTIALS:-./credentials}/ca.pem:/credentials/ca.pem:ro
      - ${SWARM_CREDENTIALS:-./credentials}/uav-1:/credentials/uav-1:ro

  follower:
    # The scalable follower of docker-compose.yml, off: see follower-k above.
    profiles: ["no-credentials"]

  follower-2:
    <<: *agent
    command: ["agent", "--role=follower", "--id=2", "--credentials=/credentials", "--credentials-role=uav-2"]
    volumes:
      - ${SWARM_CREDENTIALS:-./credentials}/ca.pem:/credentials/ca.pem:ro
      - ${SWARM_CREDENTIALS:-./credentials}/uav-2:/credentials/uav-2:ro

  follower-3:
    <<: *agent
    command: ["agent", "--role=follower", "--id=3", "--credentials=/credentials", "--credentials-role=uav-3"]
    volumes:
      - ${SWARM_CREDENTIALS:-./credentials}/ca.pem:/credentials/ca.pem:ro
      - ${SWARM_CREDENTIALS:-./credentials}/uav-3:/credentials/uav-3:ro

  zenohd:
    # The official router, with the router role's config file. Untested here (no registry
    # to pull the image from). The REST plugin only serves the healthcheck, on loopback:
    # on the network it would be a way around the access control.
    profiles: ["official-router"]
    image: eclipse/zenoh:${ZENOH_VERSION:-1.10.2}
    command:
      - -c
      - /credentials/router/zenoh.json5
      - --listen=tls/0.0.0.0:7447
      - --rest-http-port=127.0.0.1:8000
    environment:
      ZENOH_RUNTIME: "(rx: (worker_threads: 16))"
    init: true
    volumes:
      - ${SWARM_CREDENTIALS:-./credentials}/ca.pem:/credentials/ca.pem:ro
      - ${SWARM_CREDENTIALS:-./credentials}/router:/credentials/router:ro
    healthcheck:
      test: ["CMD", "wget", "-q", "-O", "/dev/null", "http://127.0.0.1:8000/@/*/router"]
      interval: 2s
      timeout: 2s
      retries: 15
      start_period: 2s
    restart: unless-stopped
