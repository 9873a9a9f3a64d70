"""MAVLink 2 signing against pymavlink 2.4.50's own implementation: with
`signing=require` on the endpoint, a GCS holding the key (SHA-256 of the
passphrase, as MAVProxy's `signing setup` derives it) is served and obeyed;
unsigned, wrong-key and replayed commands, parameter sets and mission
uploads have no effect, and each refusal is counted."""

import hashlib
import re
import signal
import subprocess
import time

from pymavlink import mavutil

from conftest import BIN, free_udp_port

M = mavutil.mavlink
PASS = "swarmgate-test-passphrase"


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
    log = open(tmp_path / "sitl.log", "w+")
    sitl = subprocess.Popen([BIN, "sitl", "--vehicles", "2",
                             "--endpoint", f"udpin:127.0.0.1:{port}?signing=require&passphrase={PASS}"],
                            stdout=log, stderr=subprocess.STDOUT)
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
    log.seek(0)
    out = log.read()
    counters = re.search(r"link counters .*unsigned_rejected=(\d+) bad_signature=(\d+) replayed=(\d+)", out)
    assert counters, out[-2000:]
    unsigned, badsig, replayed = map(int, counters.groups())
    assert unsigned >= 4 and badsig >= 3 and replayed >= 1, counters.group(0)
