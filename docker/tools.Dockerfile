# The demo's tools: pymavlink (the mission script) and MAVProxy, on the same
# Debian base as swarmgate. Build context: the repository root.
ARG RUNTIME_IMAGE=debian:bookworm-slim
FROM ${RUNTIME_IMAGE}
RUN apt-get update \
 && apt-get install -y --no-install-recommends python3 python3-venv ca-certificates \
 && rm -rf /var/lib/apt/lists/*
COPY docker/requirements.txt /tmp/requirements.txt
RUN python3 -m venv /opt/venv \
 && /opt/venv/bin/pip install --no-cache-dir --disable-pip-version-check --no-deps -r /tmp/requirements.txt
RUN useradd --system --uid 10001 --create-home --home-dir /home/tools tools
COPY examples /opt/examples
ENV PATH=/opt/venv/bin:$PATH PYTHONUNBUFFERED=1
USER tools
WORKDIR /home/tools
