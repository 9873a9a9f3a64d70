# swarmgate: a multi-stage build on standard public images.
#
#   docker build -f docker/Dockerfile -t swarmgate .        # from source (rust image)
#   docker build -f docker/Dockerfile --target prebuilt -t swarmgate .
#       # with a binary built on the host: cargo build --release first; the
#       # build stage (and its image) is then never used. This is how
#       # scripts/docker-demo.sh builds where no image can be pulled.
#
# The binary embeds the shipped config, formations and models (its
# defaults); copies are also under /usr/share/swarmgate to read or mount over.
# Endpoints and the rest come from environment variables (SWARMGATE_*, see
# `swarmgate sitl --help` and `swarmgate agent --help`).
ARG RUST_IMAGE=rust:1-slim-bookworm
ARG RUNTIME_IMAGE=debian:bookworm-slim

FROM ${RUNTIME_IMAGE} AS runtime-base
RUN useradd --system --uid 10001 --create-home --home-dir /var/lib/swarmgate swarmgate
COPY config /usr/share/swarmgate/config
COPY formations /usr/share/swarmgate/formations
COPY models /usr/share/swarmgate/models
WORKDIR /var/lib/swarmgate
USER swarmgate
# PX4/QGroundControl habits: 5760 for TCP, 14550 towards a GCS, 14560 agents.
EXPOSE 5760/tcp 14550/udp 14560/udp
HEALTHCHECK --interval=2s --timeout=5s --start-period=5s --retries=5 \
  CMD ["swarmgate", "ping", "tcp:127.0.0.1:5760", "--timeout", "3"]
ENTRYPOINT ["swarmgate"]
CMD ["sitl", "--endpoint", "tcpin:0.0.0.0:5760"]

# A binary built on the host (same Debian release as the runtime image).
FROM runtime-base AS prebuilt
ARG PREBUILT=target/release/swarmgate
COPY ${PREBUILT} /usr/local/bin/swarmgate

FROM ${RUST_IMAGE} AS build
WORKDIR /src
COPY . .
RUN cargo build --release --locked && strip target/release/swarmgate

FROM runtime-base AS runtime
COPY --from=build /src/target/release/swarmgate /usr/local/bin/swarmgate
