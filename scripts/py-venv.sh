#!/usr/bin/env bash
# Makes sure the project's Python virtualenv exists with the pinned packages
# of tests/py/requirements.txt (SWARMGATE_VENV, default
# /tmp/swarmgate-test-venv), then prints its python. Sourced or run by the
# scripts that need pymavlink, MAVProxy or MAVSDK, so each works on a fresh
# machine on its own.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv=${SWARMGATE_VENV:-/tmp/swarmgate-test-venv}
# Reinstall when the pins change (the stamp is the requirements file itself).
if ! cmp -s "$root/tests/py/requirements.txt" "$venv/.requirements" 2>/dev/null; then
  python3 -m venv "$venv" >&2
  "$venv/bin/pip" install --quiet --disable-pip-version-check -r "$root/tests/py/requirements.txt" >&2
  cp "$root/tests/py/requirements.txt" "$venv/.requirements"
fi
echo "$venv/bin/python"
