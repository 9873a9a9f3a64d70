#!/usr/bin/env bash
# Builds and runs the docker-compose demo for real, and passes only when the
# `mission` service reports the formation reached and every vehicle's
# HEARTBEAT came out of the MAVProxy service on the host's UDP port.
#
# Where no container registry can be reached (this machine), it first makes
# the one base image the Dockerfiles name, debian:bookworm-slim, from
# Debian's packages with debootstrap, and builds swarmgate on the host
# (the Dockerfile's `prebuilt` stage) instead of in the rust image.
#
#   scripts/docker-demo.sh                 # the decentralised demo (5 agent containers)
#   DEMO_VARIANT=inprocess scripts/docker-demo.sh
#   DEMO_VARIANT=shards scripts/docker-demo.sh   # 2 SITL shards, a mission container each
set -euo pipefail
cd "$(dirname "$0")/.."
t_start=$(date +%s)
project=swarmgate-demo-$$
variant=${DEMO_VARIANT:-gateway}
files=(-f docker/compose.yml)
[ "$variant" = inprocess ] && files+=(-f docker/compose.inprocess.yml)
[ "$variant" = shards ] && files=(-f docker/compose.shards.yml)
compose() { docker-compose -p "$project" "${files[@]}" "$@"; }
# The host-side check needs pymavlink: the project's pinned virtualenv,
# made here if this script runs on its own on a fresh machine.
py=${PYTHON:-$(scripts/py-venv.sh)}

# 1. The base image, unless it is there (pulled or made earlier).
if ! docker image inspect debian:bookworm-slim >/dev/null 2>&1; then
  echo "== making debian:bookworm-slim with debootstrap"
  command -v debootstrap >/dev/null || { apt-get update -q && apt-get install -y -q debootstrap; }
  root=target/docker-base/rootfs
  rm -rf "$root" && mkdir -p "$root"
  t0=$(date +%s)
  debootstrap --variant=minbase bookworm "$root" ${DEBIAN_MIRROR:-} >target/docker-base/debootstrap.log 2>&1 \
    || { tail -20 target/docker-base/debootstrap.log; exit 1; }
  # Builds inside containers reach the package registries through this
  # machine's egress, whose CA the host trusts: the local base image
  # trusts the same (apt's ca-certificates picks it up; pip is told).
  if compgen -G "/usr/local/share/ca-certificates/*.crt" >/dev/null; then
    mkdir -p "$root/usr/local/share/ca-certificates"
    cp /usr/local/share/ca-certificates/*.crt "$root/usr/local/share/ca-certificates/"
    printf '[global]\ncert = /etc/ssl/certs/ca-certificates.crt\n' >"$root/etc/pip.conf"
  fi
  rm -rf "$root"/var/cache/apt/archives/*.deb "$root"/var/lib/apt/lists/* "$root"/usr/share/doc/* "$root"/usr/share/man/*
  tar -C "$root" -c . | docker import - debian:bookworm-slim >/dev/null
  rm -rf "$root"
  echo "   made in $(( $(date +%s) - t0 )) s"
fi

# 2. swarmgate built on the host, then the images with the same Dockerfiles.
# SWARMGATE_DEMO_BIN names a binary already built instead (CI passes the
# one `cargo test` built: its dev profile is optimised enough for a demo
# of a few vehicles per container, and a release build from scratch is
# the longest step of this script).
bin=${SWARMGATE_DEMO_BIN:-}
if [ -z "$bin" ]; then
  cargo build --release --quiet
  bin=target/release/swarmgate
fi
# Stripped for the image (both profiles keep debug info for profiling).
mkdir -p target/docker-bin
strip -o target/docker-bin/swarmgate "$bin"
t0=$(date +%s)
if [ "$variant" = shards ]; then built=(sitl-0 mission-0); else built=(sitl mission); fi
SWARMGATE_BUILD_TARGET=prebuilt SWARMGATE_PREBUILT=target/docker-bin/swarmgate compose build --quiet "${built[@]}"
t_build=$(( $(date +%s) - t0 ))
echo "== images built in ${t_build} s"
docker image ls --format '   {{.Repository}}:{{.Tag}} {{.Size}}' | grep -E '^   (swarmgate|swarmgate-tools|debian):' || true

# 3s. The shards: every shard's mission container must reach its formation.
if [ "$variant" = shards ]; then
  log=target/docker-demo
  mkdir -p "$log"
  cleanup() { compose down -v --remove-orphans >/dev/null 2>&1 || true; }
  trap cleanup EXIT
  t0=$(date +%s)
  SWARMGATE_SHARD0_PORT=0 SWARMGATE_SHARD1_PORT=0 compose up -d --no-build >"$log/shards-up.log" 2>&1 \
    || { cat "$log/shards-up.log"; exit 1; }
  failed=0
  for k in 0 1; do
    id=$(compose ps -q "mission-$k")
    rc=$(timeout 420 docker wait "$id" || echo 124)
    t_k=$(( $(date +%s) - t0 ))
    docker logs "$id" >"$log/mission-$k.log" 2>&1 || true
    tail -3 "$log/mission-$k.log"
    if [ "$rc" != 0 ] || ! grep -q "formation reached\|the formation flew the centre path" "$log/mission-$k.log"; then
      echo "shard $k FAILED (mission exit $rc)"
      compose logs "sitl-$k" | tail -20
      failed=1
    else
      echo "   shard $k: its formation mission done ${t_k} s after up"
    fi
  done
  [ "$failed" = 0 ] || exit 1
  echo "== docker demo (shards) passed: up to every shard's formation reached $(( $(date +%s) - t0 )) s, whole run $(( $(date +%s) - t_start )) s"
  exit 0
fi

# 3. A ground station on the host's UDP port, as QGroundControl would listen.
gcs_port=${GCS_PORT:-14550}
gcs_host=$(docker network inspect bridge --format '{{(index .IPAM.Config 0).Gateway}}' 2>/dev/null || echo 172.17.0.1)
log=target/docker-demo
mkdir -p "$log"
"$py" - "$gcs_port" 5 240 >"$log/gcs.log" 2>&1 <<'PY' &
import sys, time
from pymavlink import mavutil
port, n, timeout = int(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3])
m = mavutil.mavlink_connection(f"udpin:0.0.0.0:{port}", dialect="common")
seen, end = set(), time.time() + timeout
while len(seen) < n and time.time() < end:
    h = m.recv_match(type="HEARTBEAT", blocking=True, timeout=1)
    if h is not None and h.get_srcComponent() == 1:
        if h.get_srcSystem() not in seen:
            print(f"heartbeat of vehicle {h.get_srcSystem()} through MAVProxy", flush=True)
        seen.add(h.get_srcSystem())
print(f"vehicles heard on UDP {port}: {sorted(seen)}", flush=True)
sys.exit(0 if len(seen) == n else 1)
PY
gcs_pid=$!

# 4. Up, until the mission service exits; its exit code is the demo's.
cleanup() { compose down -v --remove-orphans >/dev/null 2>&1 || true; }
trap cleanup EXIT
t0=$(date +%s)
set +e
GCS_HOST=$gcs_host GCS_PORT=$gcs_port SWARMGATE_TCP_PORT=${SWARMGATE_TCP_PORT:-0} \
  timeout 420 docker-compose -p "$project" "${files[@]}" up --no-build --abort-on-container-exit --exit-code-from mission \
  >"$log/compose.log" 2>&1
rc=$?
set -e
t_up=$(( $(date +%s) - t0 ))
wait "$gcs_pid"; gcs_rc=$?
grep -E "mission_1 +\||mission-1 +\|" "$log/compose.log" | tail -8 || true
cat "$log/gcs.log"
if [ "$rc" -ne 0 ] || [ "$gcs_rc" -ne 0 ] || ! grep -q "formation reached\|the formation flew the centre path" "$log/compose.log"; then
  echo "docker demo FAILED (mission exit $rc, GCS $gcs_rc); logs in $log/compose.log"
  tail -40 "$log/compose.log"
  exit 1
fi
echo "== docker demo ($variant) passed: up to formation reached ${t_up} s, whole run $(( $(date +%s) - t_start )) s"
