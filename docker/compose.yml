# The swarmgate demo: a SITL swarm of 5 vehicles in external control, one
# `swarmgate agent` container per vehicle (the decentralised deployment: no
# central unit), a pymavlink mission script, and MAVProxy forwarding every
# vehicle to UDP 14550 on the host, where QGroundControl listens.
#
#   docker compose -f docker/compose.yml up --build        (or docker-compose)
#   in-process agents instead:  -f docker/compose.yml -f docker/compose.inprocess.yml
#
# Valid for docker-compose v1 (1.27+) and docker compose v2 (Compose spec,
# no `version:`). Everything connects to the SITL's TCP port 5760 (the
# ArduPilot SITL habit); clients reconnect with back-off.

x-swarmgate: &swarmgate
  image: swarmgate:${SWARMGATE_TAG:-latest}
  init: true

x-agent: &agent
  <<: *swarmgate
  command: ["agent", "--state", "/var/lib/swarmgate/state"]
  depends_on:
    sitl:
      condition: service_healthy
  # The agent has no port to probe: its own logs report the link.
  healthcheck:
    disable: true

x-tools: &tools
  image: swarmgate-tools:${SWARMGATE_TAG:-latest}
  build:
    context: ..
    dockerfile: docker/tools.Dockerfile
  init: true
  depends_on:
    sitl:
      condition: service_healthy

services:
  sitl:
    <<: *swarmgate
    build:
      context: ..
      dockerfile: docker/Dockerfile
      # `prebuilt` copies a host-built target/release/swarmgate instead of
      # compiling in a rust image (scripts/docker-demo.sh).
      target: ${SWARMGATE_BUILD_TARGET:-runtime}
      args:
        PREBUILT: ${SWARMGATE_PREBUILT:-target/release/swarmgate}
    command: ["sitl"]
    environment:
      SWARMGATE_VEHICLES: "5"
      SWARMGATE_EXTERNAL: ${SWARMGATE_EXTERNAL:-true}
      SWARMGATE_ENDPOINTS: ${SWARMGATE_ENDPOINTS:-tcpin:0.0.0.0:5760}
      SWARMGATE_MODEL: ${SWARMGATE_MODEL:-/usr/share/swarmgate/models/localization.safetensors}
    ports:
      - "${SWARMGATE_TCP_PORT:-5760}:5760/tcp"
    healthcheck:
      test: ["CMD", "swarmgate", "ping", "tcp:127.0.0.1:5760", "--timeout", "3"]
      interval: 2s
      timeout: 5s
      retries: 10
      start_period: 5s

  agent-1:
    <<: *agent
    environment: {SWARMGATE_ENDPOINT: "${SWARMGATE_AGENT_ENDPOINT:-tcp:sitl:5760}", SWARMGATE_SYSID: "1"}
  agent-2:
    <<: *agent
    environment: {SWARMGATE_ENDPOINT: "${SWARMGATE_AGENT_ENDPOINT:-tcp:sitl:5760}", SWARMGATE_SYSID: "2"}
  agent-3:
    <<: *agent
    environment: {SWARMGATE_ENDPOINT: "${SWARMGATE_AGENT_ENDPOINT:-tcp:sitl:5760}", SWARMGATE_SYSID: "3"}
  agent-4:
    <<: *agent
    environment: {SWARMGATE_ENDPOINT: "${SWARMGATE_AGENT_ENDPOINT:-tcp:sitl:5760}", SWARMGATE_SYSID: "4"}
  agent-5:
    <<: *agent
    environment: {SWARMGATE_ENDPOINT: "${SWARMGATE_AGENT_ENDPOINT:-tcp:sitl:5760}", SWARMGATE_SYSID: "5"}

  # Waits for every vehicle and agent, launches, uploads the formation-centre
  # mission to the agents, starts it, prints the distances to the slots and
  # exits 0 once the formation is reached (1 on any timeout).
  mission:
    <<: *tools
    command: ["python", "/opt/examples/centre_mission.py", "--connect", "tcp:sitl:5760",
              "--agents", "--wait", "60", "--timeout", "240"]

  mavproxy:
    <<: *tools
    command: ["mavproxy.py", "--master", "tcp:sitl:5760",
              "--out", "udpout:${GCS_HOST:-host.docker.internal}:${GCS_PORT:-14550}",
              "--daemon", "--non-interactive", "--state-basedir", "/tmp"]
    extra_hosts:
      - "host.docker.internal:host-gateway"
