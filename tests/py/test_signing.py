"""MAVLink 2 signing against pymavlink 2.4.50's and MAVProxy 1.8.75's own
implementations: with `signing=require` on the endpoint (UDP or TCP), a GCS
holding the key (SHA-256 of the passphrase, as MAVProxy's `signing setup`
derives it) is served and obeyed; unsigned, wrong-key and replayed
commands, parameter sets and mission uploads have no effect, and each
refusal is counted. Timestamps keep increasing across a crash and restart
when a state directory is set."""

import hashlib
import json
import re
import signal
import socket
import subprocess
import time

from pymavlink import mavutil

from conftest import BIN, free_udp_port, mavproxy_session

M = mavutil.mavlink
PASS = "swarmgate-test-passphrase"


def start_sitl(tmp_path, *endpoints):
    """Two vehicles on `endpoints`, logging to tmp_path/sitl.log (returned
    open, for the counters it prints at exit)."""
    log = open(tmp_path / "sitl.log", "w+")
    args = [a for e in endpoints for a in ("--endpoint", e)]
    return subprocess.Popen([BIN, "sitl", "--vehicles", "2", *args], stdout=log, stderr=subprocess.STDOUT), log


def refusals(log, endpoint=""):
    """The refusal counters of the last `link counters` line (of the
    endpoint whose URL starts with `endpoint`) the SITL logged."""
    log.seek(0)
    out = log.read()
    lines = [l for l in out.splitlines() if "link counters" in l and f"endpoint={endpoint}" in l]
    assert lines, out[-2000:]
    return {k: int(re.search(rf"\b{k}=(\d+)", lines[-1]).group(1))
            for k in ("unsigned_rejected", "bad_signature", "replayed")}


def link(port, key=None):
    c = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255, source_component=190,
                                   dialect="common")
    if key is not None:
        c.setup_signing(key, sign_outgoing=True)
    return c


def recv(c, types, cond=lambda m: True, timeout=3.0):
    end = time.time() + timeout
    while time.time() < end:
        m = c.recv_match(type=types, blocking=True, timeout=0.2)
        if m is not None and cond(m):
            return m
    return None


def hello(c):
    c.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)


def param(c, name):
    c.mav.param_request_read_send(1, 1, name.encode(), -1)
    m = recv(c, "PARAM_VALUE", lambda m: m.get_srcSystem() == 1 and m.param_id == name)
    assert m is not None, f"no PARAM_VALUE {name}"
    return m.param_value


def test_signing_required_keeps_unsigned_wrong_key_and_replayed_frames_out(tmp_path, monkeypatch):
    # pymavlink signs only MAVLink 2, which it speaks when MAVLINK20 is set
    # as its connections load the dialect.
    monkeypatch.setenv("MAVLINK20", "1")
    port = free_udp_port()
    key = hashlib.sha256(PASS.encode()).digest()
    sitl, log = start_sitl(tmp_path, f"udpin:127.0.0.1:{port}?signing=require&passphrase={PASS}")
    good = link(port, key)
    try:
        # Heard only once our heartbeat is accepted; pymavlink with a key
        # and no allow_unsigned callback drops unsigned frames, so what
        # arrives was validly signed by the vehicles.
        hb = None
        for _ in range(20):
            hello(good)
            hb = recv(good, "HEARTBEAT", lambda m: m.get_srcSystem() == 1, timeout=0.5)
            if hb:
                break
        assert hb is not None, "no signed heartbeat"
        assert hb.get_signed()
        good.mav.param_set_send(1, 1, b"FORM_ORIG_N", 3.0, M.MAV_PARAM_TYPE_REAL32)
        assert recv(good, "PARAM_VALUE", lambda m: m.param_id == "FORM_ORIG_N").param_value == 3.0

        # Unsigned: no parameter change, no arming, no mission, no reply.
        bad = link(port)
        hello(bad)
        bad.mav.param_set_send(1, 1, b"FORM_ORIG_N", 99.0, M.MAV_PARAM_TYPE_REAL32)
        bad.mav.command_long_send(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 21196, 0, 0, 0, 0, 0)
        bad.mav.mission_count_send(1, 1, 1, M.MAV_MISSION_TYPE_MISSION)
        assert recv(bad, None, timeout=1.5) is None, "an unsigned peer was answered"
        # Wrong key: the same, signed with another passphrase.
        wrong = link(port, hashlib.sha256(b"not the passphrase").digest())
        hello(wrong)
        wrong.mav.param_set_send(1, 1, b"FORM_ORIG_N", 77.0, M.MAV_PARAM_TYPE_REAL32)
        wrong.mav.command_long_send(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 21196, 0, 0, 0, 0, 0)
        time.sleep(0.5)
        assert param(good, "FORM_ORIG_N") == 3.0
        # Replay: a signed PARAM_SET captured and sent again later.
        captured = good.mav.param_set_encode(1, 1, b"FORM_ORIG_N", 5.0, M.MAV_PARAM_TYPE_REAL32).pack(good.mav)
        good.write(captured)
        assert recv(good, "PARAM_VALUE", lambda m: m.param_id == "FORM_ORIG_N" and m.param_value == 5.0)
        good.mav.param_set_send(1, 1, b"FORM_ORIG_N", 6.0, M.MAV_PARAM_TYPE_REAL32)
        assert recv(good, "PARAM_VALUE", lambda m: m.param_id == "FORM_ORIG_N" and m.param_value == 6.0)
        good.write(captured)
        time.sleep(0.5)
        assert param(good, "FORM_ORIG_N") == 6.0
        # Nothing armed, no mission stored.
        hb = recv(good, "HEARTBEAT", lambda m: m.get_srcSystem() == 1)
        assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
        good.mav.mission_request_list_send(1, 1)
        assert recv(good, "MISSION_COUNT", lambda m: m.get_srcSystem() == 1).count == 0
    finally:
        sitl.send_signal(signal.SIGINT)
        sitl.wait(10)
    c = refusals(log)
    assert c["unsigned_rejected"] >= 4 and c["bad_signature"] >= 3 and c["replayed"] >= 1, c


def free_tcp_port():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    p = s.getsockname()[1]
    s.close()
    return p


def signed_ts(m):
    """The signing timestamp of a received signed message (link id, 6-byte
    timestamp and 6-byte signature end the frame)."""
    b = m.get_msgbuf()
    return int.from_bytes(b[-12:-6], "little")


def test_signing_on_tcp_endpoints(tmp_path, monkeypatch):
    monkeypatch.setenv("MAVLINK20", "1")
    port = free_tcp_port()
    key = hashlib.sha256(PASS.encode()).digest()
    sitl, log = start_sitl(tmp_path, f"tcpin:127.0.0.1:{port}?signing=require&passphrase={PASS}")
    try:
        good = None
        for _ in range(50):
            try:
                good = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=255,
                                                  source_component=190, dialect="common", autoreconnect=False)
                break
            except OSError:
                time.sleep(0.1)
        assert good is not None, "tcpin never listened"
        good.setup_signing(key, sign_outgoing=True)
        hb = recv(good, "HEARTBEAT", lambda m: m.get_srcSystem() == 1, timeout=5)
        assert hb is not None and hb.get_signed(), "no signed heartbeat over TCP"
        good.mav.param_set_send(1, 1, b"FORM_ORIG_N", 4.0, M.MAV_PARAM_TYPE_REAL32)
        assert recv(good, "PARAM_VALUE", lambda m: m.param_id == "FORM_ORIG_N" and m.param_value == 4.0)
        # A second, unsigned TCP client and a wrong-key one are not obeyed.
        bad = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=254, source_component=190,
                                         dialect="common", autoreconnect=False)
        bad.mav.param_set_send(1, 1, b"FORM_ORIG_N", 99.0, M.MAV_PARAM_TYPE_REAL32)
        bad.mav.command_long_send(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 21196, 0, 0, 0, 0, 0)
        wrong = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=253, source_component=190,
                                           dialect="common", autoreconnect=False)
        wrong.setup_signing(hashlib.sha256(b"not it").digest(), sign_outgoing=True)
        wrong.mav.param_set_send(1, 1, b"FORM_ORIG_N", 77.0, M.MAV_PARAM_TYPE_REAL32)
        time.sleep(1.0)
        assert param(good, "FORM_ORIG_N") == 4.0
        hb = recv(good, "HEARTBEAT", lambda m: m.get_srcSystem() == 1)
        assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    finally:
        sitl.send_signal(signal.SIGINT)
        sitl.wait(10)
    c = refusals(log)
    assert c["unsigned_rejected"] >= 2 and c["bad_signature"] >= 1, c


def test_signing_timestamps_keep_increasing_across_a_crash(tmp_path, monkeypatch):
    """The stored floor is written before a timestamp at or above it is
    used, so even a SIGKILL cannot make the restarted SITL reuse one; it
    starts at the floor, ahead of the wall clock."""
    monkeypatch.setenv("MAVLINK20", "1")
    key = hashlib.sha256(PASS.encode()).digest()
    state = tmp_path / "state"
    state.mkdir()

    def run():
        port = free_udp_port()
        p = subprocess.Popen([BIN, "sitl", "--vehicles", "1", "--state", str(state), "--endpoint",
                              f"udpin:127.0.0.1:{port}?signing=sign&passphrase={PASS}"],
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        return p, link(port, key)

    sitl, c = run()
    try:
        stamps = []
        end = time.time() + 3
        while time.time() < end:
            hello(c)
            m = recv(c, "HEARTBEAT", lambda m: m.get_srcSystem() == 1 and m.get_signed(), timeout=0.3)
            if m:
                stamps.append(signed_ts(m))
        assert len(stamps) >= 2 and stamps == sorted(stamps), stamps
    finally:
        sitl.kill()  # no shutdown step at all
        sitl.wait(10)
    floor = json.loads((state / "signing.json").read_text())["signing_timestamp_floor"]
    assert floor > max(stamps)
    sitl, c = run()
    try:
        first = None
        for _ in range(20):
            hello(c)
            first = recv(c, "HEARTBEAT", lambda m: m.get_srcSystem() == 1 and m.get_signed(), timeout=0.3)
            if first:
                break
        assert first is not None
        assert signed_ts(first) >= floor > max(stamps)
    finally:
        sitl.send_signal(signal.SIGINT)
        sitl.wait(10)


def test_mavproxy_signing_headless(tmp_path):
    """MAVProxy's own `signing key` command: unsigned and wrong-key, its
    arming and parameter requests are refused; with the key, it loads the
    parameters and sets one. An unsigned local endpoint (per-endpoint
    policy) lets the test read the outcome."""
    port, obs_port = free_udp_port(), free_udp_port()
    sitl, log = start_sitl(tmp_path, f"udpout:127.0.0.1:{port}?signing=require&passphrase={PASS}",
                           f"udpin:127.0.0.1:{obs_port}")
    script = [
        (6, "arm throttle"),
        (2, "signing key not-the-passphrase"),
        (1, "arm throttle"),
        (2, "param fetch"),
        (3, f"signing key {PASS}"),
        (1, "param fetch"),
        (5, "param set FORM_ORIG_N 3"),
        (2, "param show FORM_ORIG_N"),
        (1, "exit"),
    ]
    try:
        out = mavproxy_session(f"udpin:127.0.0.1:{port}", script, tmp_path)
        obs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{obs_port}", source_system=250,
                                         source_component=190, dialect="common")
        v = None
        for _ in range(10):
            hello(obs)
            obs.mav.param_request_read_send(1, 1, b"FORM_ORIG_N", -1)
            v = recv(obs, "PARAM_VALUE", lambda m: m.get_srcSystem() == 1 and m.param_id == "FORM_ORIG_N",
                     timeout=0.5)
            if v:
                break
        hb = recv(obs, "HEARTBEAT", lambda m: m.get_srcSystem() == 1)
    finally:
        sitl.send_signal(signal.SIGINT)
        sitl.wait(10)
    print(out)
    # The parameters arrived only after the second (right) key was set.
    assert out.count("Setup signing key") == 2, out
    # The whole table, as many as the vehicle says it has.
    assert v is not None and v.param_value == 3.0
    full = f"Received {v.param_count} parameters"
    assert full in out, out
    assert out.find(full) > out.rfind("Setup signing key"), out
    assert "FORM_ORIG_N      3.0" in out, out
    assert "COMPONENT_ARM_DISARM: ACCEPTED" not in out
    assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    c = refusals(log, "udpout:")
    assert c["unsigned_rejected"] >= 1 and c["bad_signature"] >= 1, c
