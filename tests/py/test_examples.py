"""The example scripts of examples/ (the three ways to fly a formation
mission) run against `swarmgate sitl` and must end with exit code 0."""

import os
import signal
import subprocess
import sys

import pytest

from conftest import BIN, ROOT, free_udp_port


@pytest.mark.parametrize("script", [
    "formation_library.py",
    "waypoint_missions.py",
    "centre_mission.py",
    # Sharp corners at 4.5 m/s: the slot rounds them within the vehicle's
    # acceleration, so the agent stays with it the whole way.
    "waypoint_missions.py --path zigzag --speed 4.5 --max-error 0.5",
])
def test_example_reaches_its_goal(script):
    port = free_udp_port()
    # Five vehicles at 8x real time: the greedy agents, since the test
    # build's rollouts (about 4 ms a decision) would not keep up.
    sitl = subprocess.Popen([BIN, "sitl", "--speedup", "8", "--rollout-horizon", "0",
                             "--endpoint", f"udpout:127.0.0.1:{port}"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        name, *args = script.split()
        r = subprocess.run([sys.executable, os.path.join(ROOT, "examples", name), *args, "--connect", f"udpin:127.0.0.1:{port}"],
                           capture_output=True, text=True, timeout=240)
    finally:
        sitl.send_signal(signal.SIGINT)
        _, err = sitl.communicate(timeout=10)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:] + err[-2000:]
    assert sitl.returncode == 0, err
