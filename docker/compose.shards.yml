# Beyond one machine: K SITL shards, each its own MAVLink network (its
# own container, address and host port, system ids 1..N), and a ground
# station container per shard that flies the formation mission against its
# shard and exits 0 when the formation is reached. Here K = 2 of 5
# vehicles; a shard is one `sitl-K` + `mission-K` pair, so more are the
# same two services again with the next K (and host port 5760 + K).
#
#   docker compose -f docker/compose.shards.yml up --build     (or docker-compose)
#   scripts/docker-demo.sh with DEMO_VARIANT=shards runs it as the test does
#
# On Kubernetes the same images run unchanged: one StatefulSet of shards
# (each pod `swarmgate sitl --endpoint tcpin:0.0.0.0:5760`, the pod's
# ordinal giving its shard; a headless Service names them sitl-0, sitl-1,
# ...) and one Job per shard running the mission image against
# tcp:sitl-K.<service>:5760. Nothing in swarmgate coordinates the shards:
# each is a whole MAVLink network with its own clock.
#
# Valid for docker-compose v1 (1.27+) and docker compose v2 (no `version:`).

x-shard: &shard
  image: swarmgate:${SWARMGATE_TAG:-latest}
  init: true
  command: ["sitl", "--endpoint", "tcpin:0.0.0.0:5760"]
  environment:
    SWARMGATE_VEHICLES: "${SWARMGATE_SHARD_VEHICLES:-5}"
    SWARMGATE_EXTERNAL: "false"
  healthcheck:
    test: ["CMD", "swarmgate", "ping", "tcp:127.0.0.1:5760", "--timeout", "3"]
    interval: 2s
    timeout: 5s
    retries: 10
    start_period: 5s

x-mission: &mission
  image: swarmgate-tools:${SWARMGATE_TAG:-latest}
  init: true

services:
  sitl-0:
    <<: *shard
    build:
      context: ..
      dockerfile: docker/Dockerfile
      target: ${SWARMGATE_BUILD_TARGET:-runtime}
      args:
        PREBUILT: ${SWARMGATE_PREBUILT:-target/release/swarmgate}
    ports:
      - "${SWARMGATE_SHARD0_PORT:-5760}:5760/tcp"

  mission-0:
    <<: *mission
    build:
      context: ..
      dockerfile: docker/tools.Dockerfile
    command: ["python", "/opt/examples/centre_mission.py", "--connect", "tcp:sitl-0:5760",
              "--vehicles", "${SWARMGATE_SHARD_VEHICLES:-5}", "--wait", "60", "--timeout", "240"]
    depends_on:
      sitl-0:
        condition: service_healthy

  sitl-1:
    <<: *shard
    ports:
      - "${SWARMGATE_SHARD1_PORT:-5761}:5760/tcp"

  mission-1:
    <<: *mission
    command: ["python", "/opt/examples/centre_mission.py", "--connect", "tcp:sitl-1:5760",
              "--vehicles", "${SWARMGATE_SHARD_VEHICLES:-5}", "--wait", "60", "--timeout", "240"]
    depends_on:
      sitl-1:
        condition: service_healthy
