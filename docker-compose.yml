# A leader-follower swarm, one container per process, over a Zenoh router.
#
#   docker compose up -d                          # paper scenario: leader + 2 followers
#   SWARM_MIN_AGENTS=4 docker compose up -d --scale follower=3
#   docker compose up -d --scale follower=5       # while running: new followers join the tail
#   docker compose logs -f plant                  # ends with "SUMMARY {...}"
#   docker compose down                           # recordings stay in ./recordings
#
# The Rerun web viewer (profile "viewer"), the recorder streaming to it:
#   SWARM_RERUN_URL=rerun+http://viewer:9876/proxy docker compose --profile viewer up -d
#   open http://localhost:9090/?url=rerun%2Bhttp%3A%2F%2Flocalhost%3A9876%2Fproxy
#
# Configuration is by environment (or an .env file beside this one); see README "Docker".
# Every process connects to the router (multicast scouting is off everywhere): point
# SWARM_CONNECT at a router on another host, with SWARM_ZENOH_MODE=client, to spread a swarm
# over several machines.

x-swarm: &swarm
  image: ${SWARM_IMAGE:-swarm:latest}
  build:
    context: .
    args:
      BASE_IMAGE: ${SWARM_BASE_IMAGE:-python:3.11-slim}
  # tini as PID 1: forwards SIGTERM (docker stop, scale down) and reaps children.
  init: true
  environment: &swarm-env
    SWARM_CONNECT: ${SWARM_CONNECT:-tcp/router:7447}
    SWARM_RUN_ID: ${SWARM_RUN_ID:-compose}
    SWARM_SCENARIO: ${SWARM_SCENARIO:-paper}
    SWARM_REALTIME: ${SWARM_REALTIME:-0}
    SWARM_SPEED: ${SWARM_SPEED:-1}
    # peer (default): direct links between the containers of this project's network.
    # client: everything through the router; for the containers of another host, whose
    # network the others cannot reach (README "Docker Compose", many hosts).
    SWARM_ZENOH_MODE: ${SWARM_ZENOH_MODE:-peer}

services:
  router:
    # The official Zenoh router. Multicast scouting off: every process connects here.
    # The REST plugin (port 8000, not published) only serves the healthcheck.
    image: eclipse/zenoh:${ZENOH_VERSION:-1.10.2}
    command:
      - --listen=tcp/0.0.0.0:7447
      - --no-multicast-scouting
      - --rest-http-port=8000
      # The swarm's message size bound (SWARM_MAX_MESSAGE_BYTES, 8 MiB; zenohd's default is
      # 1 GiB): a larger message is dropped here instead of reassembled and forwarded.
      - --cfg=transport/link/rx/max_message_size:8388608
    environment:
      # Receive workers of their own (zenohd's default is 2): a client cut off the network
      # blocks one in a lingering close() for up to 10 s (swarm/cli.py, ZENOH_RUNTIMES).
      ZENOH_RUNTIME: "(rx: (worker_threads: 16))"
    init: true
    ports:
      # Loopback by default (host tools can `--connect tcp/127.0.0.1:7447`); set
      # SWARM_ROUTER_PUBLISH=0.0.0.0:7447 to let other hosts in, or 127.0.0.1: for
      # an ephemeral port.
      - "${SWARM_ROUTER_PUBLISH:-127.0.0.1:7447}:7447"
    healthcheck:
      # busybox wget (the image is Alpine); any answer of the admin space means "up".
      test: ["CMD", "wget", "-q", "-O", "/dev/null", "http://127.0.0.1:8000/@/*/router"]
      interval: 2s
      timeout: 2s
      retries: 15
      start_period: 2s
    restart: unless-stopped

  recorder:
    <<: *swarm
    # Runs as the invoking user so that ./recordings/<run>.mcap is theirs (and so that
    # it may write to ./recordings at all): 1000 unless told otherwise,
    #   SWARM_UID=$(id -u) SWARM_GID=$(id -g) docker compose up
    # (not UID/GID: bash's UID is read-only and not exported).
    user: "${SWARM_UID:-1000}:${SWARM_GID:-1000}"
    command: ["record", "--out", "/recordings"]
    environment:
      <<: *swarm-env
      # Empty: record only. With the viewer: rerun+http://viewer:9876/proxy
      SWARM_RERUN_URL: ${SWARM_RERUN_URL:-}
    volumes:
      - ${SWARM_RECORDINGS:-./recordings}:/recordings
    depends_on:
      router:
        condition: service_healthy
    healthcheck:
      # Ready: its file is open and its Zenoh session is up (a TCP connection to the
      # router's port is established); it subscribes right then, so the plant may start
      # without losing a tick. (A file alone could be a previous run's.)
      test:
        - CMD
        - python
        - -c
        - |
          import os, pathlib, sys
          port = int(os.environ["SWARM_CONNECT"].split(",")[0].rsplit(":", 1)[1])
          tables = [t for t in ("/proc/net/tcp", "/proc/net/tcp6") if os.path.exists(t)]
          rows = [r.split() for t in tables for r in open(t).readlines()[1:]]
          up = any(r[2].endswith(":%04X" % port) and r[3] == "01" for r in rows)
          out = pathlib.Path("/recordings", os.environ["SWARM_RUN_ID"] + ".mcap")
          sys.exit(0 if up and out.is_file() else 1)
      interval: 1s
      timeout: 3s
      retries: 60
    # A crash restarts it; the end of the run (exit 0) does not. A restart never touches
    # the file of before: it records into the next part, /recordings/<run>.1.mcap, .2, ...
    # (each a complete MCAP of what arrived while it ran; `swarm record` opens only new files).
    restart: on-failure
    # SIGTERM finalises the MCAP footer; give it time before SIGKILL.
    stop_grace_period: 20s

  plant:
    <<: *swarm
    command: ["plant"]
    environment:
      <<: *swarm-env
      # Start once this many agents joined (empty: the scenario's fleet.count).
      SWARM_MIN_AGENTS: ${SWARM_MIN_AGENTS:-}
    depends_on:
      router:
        condition: service_healthy
      recorder:
        condition: service_healthy
    # The plant owns the run: a finished run (exit 0) stays finished; a crash restarts
    # it, waiting for agents again (the running agents join it; one that exited on losing
    # it for 15 s is restarted too).
    restart: on-failure

  leader:
    <<: *swarm
    command: ["agent", "--role", "leader"]
    depends_on:
      router:
        condition: service_healthy
      # The agent retries the plant's join queryable (--join-timeout), so "started"
      # is enough here; the plant only starts ticking once enough agents joined.
      plant:
        condition: service_started
    restart: on-failure

  follower:
    # Scalable: no container_name, no host port; the UAV id comes from the plant's
    # join reply, never from the replica index. `--scale follower=N` at any time.
    <<: *swarm
    command: ["agent", "--role", "follower"]
    deploy:
      replicas: 2
    depends_on:
      router:
        condition: service_healthy
      plant:
        condition: service_started
    # A follower that crashes is restarted and rejoins (at the tail of the chain).
    # Note: `docker kill` is a manual stop to Docker, which no restart policy undoes.
    restart: on-failure

  viewer:
    # The Rerun web viewer and its gRPC proxy (the recorder streams to the proxy; the
    # browser loads the viewer from 9090 and then connects to the proxy on 9876).
    <<: *swarm
    profiles: ["viewer"]
    entrypoint: ["rerun"]
    command:
      - --serve-web
      - --bind=0.0.0.0
      - --web-viewer-port=9090
      - --port=9876
    environment: {}
    ports:
      - "${SWARM_VIEWER_BIND:-127.0.0.1}:${SWARM_VIEWER_PORT:-9090}:9090"
      - "${SWARM_VIEWER_BIND:-127.0.0.1}:${SWARM_VIEWER_GRPC_PORT:-9876}:9876"
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request as u; u.urlopen('http://127.0.0.1:9090/', timeout=2)"]
      interval: 2s
      timeout: 3s
      retries: 15
    restart: unless-stopped
