"""Fixtures for the real-client test layer: a `swarmgate sitl` process on
loopback, and pymavlink connections to it. Vehicles speak first (udpout
towards the GCS), as they do towards QGroundControl."""

import os
import signal
import socket
import subprocess
import sys
import time

import pytest
from pymavlink import mavutil

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
BIN = os.environ.get("SWARMGATE_BIN", os.path.join(ROOT, "target", "debug", "swarmgate"))


def library_index(name):
    """FORM_ID of a library formation, as `swarmgate formations list --set all` numbers them."""
    out = subprocess.run([BIN, "formations", "list", "--set", "all"],
                         capture_output=True, text=True, check=True).stdout.splitlines()[1:]
    return [l.split()[1] for l in out].index(name)


def free_udp_port():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    p = s.getsockname()[1]
    s.close()
    return p


class Sitl:
    def __init__(self, tmp_path, vehicles=5, extra=()):
        self.port = free_udp_port()
        self.vehicles = vehicles
        self.tlog = str(tmp_path / "run.tlog")
        self.log = open(tmp_path / "sitl.log", "w+")
        self.cmd = [
            BIN, "sitl", "--vehicles", str(vehicles),
            "--endpoint", f"udpout:127.0.0.1:{self.port}",
            "--tlog", self.tlog, *extra,
        ]
        # The GCS socket must exist before the vehicles send to it.
        self.gcs = mavutil.mavlink_connection(
            f"udpin:127.0.0.1:{self.port}", source_system=255, source_component=190, dialect="common")
        self.proc = subprocess.Popen(self.cmd, stdout=self.log, stderr=subprocess.STDOUT)

    def output(self):
        self.log.flush()
        self.log.seek(0)
        return self.log.read()

    def stop(self):
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                raise AssertionError("sitl did not stop on SIGINT:\n" + self.output())
        self.gcs.close()
        return self.proc.returncode

    def drain(self):
        """Discards what is buffered (telemetry piles up while a test sleeps)."""
        while self.gcs.recv_match(blocking=False) is not None:
            pass

    def recv(self, types, timeout=5.0, cond=lambda m: True):
        end = time.time() + timeout
        while time.time() < end:
            m = self.gcs.recv_match(type=types, blocking=True, timeout=max(0.01, end - time.time()))
            if m is not None and cond(m):
                return m
        raise AssertionError(f"no {types} within {timeout} s; sitl log:\n{self.output()[-3000:]}")

    def command(self, target, cmd, *params, timeout=3.0):
        p = list(params) + [0.0] * (7 - len(params))
        self.gcs.mav.command_long_send(target, 1, cmd, 0, *p)
        return self.recv("COMMAND_ACK", timeout, lambda m: m.get_srcSystem() == target and m.command == cmd)


@pytest.fixture
def sitl(tmp_path, request):
    marker = request.node.get_closest_marker("sitl_args")
    args = marker.args if marker else ()
    s = Sitl(tmp_path, extra=args)
    yield s
    code = s.stop()
    assert code == 0, f"sitl exited {code}:\n{s.output()[-3000:]}"


def mavproxy_session(master, script, cwd, timeout=20):
    """Runs MAVProxy headless on `master`, typing each (wait_s, line) of
    `script` at its prompt as a user would; returns what it printed."""
    exe = os.path.join(os.path.dirname(sys.executable), "mavproxy.py")
    cmd = [exe] if os.path.exists(exe) else [sys.executable, "-m", "MAVProxy.mavproxy"]
    mp = subprocess.Popen(cmd + [f"--master={master}", "--target-system=1"],
                          cwd=cwd, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                          stderr=subprocess.STDOUT, text=True)
    try:
        for wait, line in script:
            time.sleep(wait)
            mp.stdin.write(line + "\n")
            mp.stdin.flush()
        out, _ = mp.communicate(timeout=timeout)
    finally:
        if mp.poll() is None:
            mp.kill()
    return out
