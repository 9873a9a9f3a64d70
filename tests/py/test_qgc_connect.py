"""QGroundControl's initial-connect sequence, replayed with pymavlink
exactly as its InitialConnectStateMachine runs it for every vehicle it
hears, against 250 vehicles on one link: REQUEST_MESSAGE AUTOPILOT_VERSION,
PROTOCOL_VERSION (PX4 only; QGroundControl skips it for ArduPilot),
component information (COMPONENT_METADATA; a refusal ends the step),
AVAILABLE_MODES (standard modes), the full parameter list, then the
mission, the fence and the rally points (the last two because
AUTOPILOT_VERSION advertises them). The vehicles run their states at once,
as QGroundControl does; a lost reply is asked again after a second.

Run directly (`python tests/py/test_qgc_connect.py --vehicles 250
--flavour px4`) it prints the time the whole sequence took."""

import subprocess
import sys
import time

import pytest
from pymavlink import mavutil

from conftest import BIN, free_udp_port

M = mavutil.mavlink
STEPS = ["version", "protocol", "compinfo", "modes", "params", "mission", "fence", "rally", "done"]


class Vehicle:
    def __init__(self, sysid, flavour):
        self.sysid = sysid
        self.step = 0
        self.sent = 0.0
        self.flavour = flavour
        self.caps = 0
        self.modes = {}
        self.params = {}
        self.param_count = None
        self.max_proto = None
        self.counts = {}
        self.ack = None
        self.got = False
        self.sends = {}

    @property
    def name(self):
        return STEPS[self.step]


def request_message(gcs, sysid, msg_id, p2=0):
    gcs.mav.command_long_send(sysid, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, msg_id, p2, 0, 0, 0, 0, 0)


def start(gcs, v):
    """Sends the request of the vehicle's current step (again, on a retry)."""
    v.sent = time.time()
    s = v.name
    v.sends[s] = v.sends.get(s, 0) + 1
    if s == "version":
        request_message(gcs, v.sysid, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    elif s == "protocol":
        request_message(gcs, v.sysid, 300)  # PROTOCOL_VERSION
    elif s == "compinfo":
        request_message(gcs, v.sysid, 397)  # COMPONENT_METADATA
    elif s == "modes":
        request_message(gcs, v.sysid, 435, 0)  # AVAILABLE_MODES, all of them
    elif s == "params":
        if v.param_count is None:
            gcs.mav.param_request_list_send(v.sysid, 1)
        else:
            for i in set(range(v.param_count)) - set(v.params):
                gcs.mav.param_request_read_send(v.sysid, 1, b"", i)
    elif s in ("mission", "fence", "rally"):
        t = {"mission": 0, "fence": 1, "rally": 2}[s]
        gcs.mav.mission_request_list_send(v.sysid, 1, t)


def advance(gcs, v):
    v.step += 1
    v.ack, v.got = None, False
    if v.name == "protocol" and v.flavour == "ardupilot":
        v.step += 1
    if v.name == "fence" and not v.caps & M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE:
        v.step += 1
    if v.name == "rally" and not v.caps & M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY:
        v.step += 1
    if v.name != "done":
        start(gcs, v)


def on_message(gcs, v, m):
    """A request-message step ends, as in QGroundControl's command queue,
    once its COMMAND_ACK and (when accepted) its message(s) are in."""
    t = m.get_type()
    s = v.name
    if t == "COMMAND_ACK" and m.command == M.MAV_CMD_REQUEST_MESSAGE and s in ("version", "protocol", "compinfo", "modes"):
        # COMMAND_ACK does not say which message was asked for, so a late
        # reply to a retried earlier request can arrive in this step (the
        # link is busy with 250 vehicles' telemetry). Only the one reply
        # this step cannot be is taken as stale: an accepted ack while
        # component information is asked (never served), a refusal while
        # the modes are asked after component information was retried.
        # A vehicle that accepted component information would stay in that
        # step and fail the run as stuck.
        if s == "compinfo":
            if m.result == M.MAV_RESULT_ACCEPTED:
                return
            # Not served: QGroundControl goes on without component metadata.
            advance(gcs, v)
            return
        if s == "modes" and m.result != M.MAV_RESULT_ACCEPTED and v.sends.get("compinfo", 0) > 1:
            return
        assert m.result == M.MAV_RESULT_ACCEPTED, (v.sysid, s, m.result)
        v.ack = m.result
    elif s == "version" and t == "AUTOPILOT_VERSION":
        v.caps = m.capabilities
        v.got = True
    elif s == "protocol" and t in ("PROTOCOL_VERSION", "UNKNOWN_300"):
        # pymavlink 2.4.50's dialects lack PROTOCOL_VERSION (QGroundControl's
        # have it): read max_version from the raw MAVLink 2 frame (payload
        # from byte 10: version, min_version, max_version, the hashes;
        # trailing zeros cut).
        frame = bytes(m.data)
        raw = frame[10:10 + frame[1]] + bytes(22)
        v.max_proto = int.from_bytes(raw[4:6], "little")
        v.got = True
    elif s == "modes" and t == "AVAILABLE_MODES":
        v.modes[m.mode_index] = m
        v.got = len(v.modes) == m.number_modes
    if s in ("version", "protocol", "modes") and v.got and v.ack is not None:
        advance(gcs, v)
        return
    if s == "params" and t == "PARAM_VALUE":
        v.params[m.param_index] = m.param_value
        v.param_count = m.param_count
        if len(v.params) == v.param_count:
            advance(gcs, v)
    elif s in ("mission", "fence", "rally") and t == "MISSION_COUNT":
        v.counts[s] = m.count
        if m.count == 0:
            advance(gcs, v)
        else:
            gcs.mav.mission_request_int_send(v.sysid, 1, 0, m.mission_type)


def connect_all(port, n, flavour, timeout=90):
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255,
                                     source_component=190, dialect="development")
    proc = subprocess.Popen([BIN, "sitl", "--vehicles", str(n), "--flavour", flavour,
                             "--endpoint", f"udpout:127.0.0.1:{port}"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    vehicles = {}
    try:
        end = time.time() + timeout
        t0 = None
        while time.time() < end:
            m = gcs.recv_match(blocking=True, timeout=0.2)
            now = time.time()
            if m is not None and m.get_type() != "BAD_DATA":
                s = m.get_srcSystem()
                if m.get_type().startswith("UNKNOWN_"):
                    # pymavlink does not parse the header of a message it
                    # does not know: the sender is byte 5 of the frame.
                    s = bytes(m.data)[5]
                if m.get_type() == "HEARTBEAT" and s not in vehicles and 1 <= s <= n:
                    # A new vehicle: its state machine starts.
                    t0 = t0 or now
                    vehicles[s] = Vehicle(s, flavour)
                    start(gcs, vehicles[s])
                elif s in vehicles:
                    on_message(gcs, vehicles[s], m)
            pending = [v for v in vehicles.values() if v.name != "done"]
            if len(vehicles) == n and not pending:
                return now - t0, vehicles
            for v in pending:
                if now - v.sent > 1.0:
                    start(gcs, v)
        stuck = {s: v.name for s, v in vehicles.items() if v.name != "done"}
        raise AssertionError(f"{len(vehicles)} of {n} heard; stuck: {dict(list(stuck.items())[:10])}")
    finally:
        proc.send_signal(2)
        _, err = proc.communicate(timeout=20)
        gcs.close()
        assert proc.returncode == 0, err[-2000:]


@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
def test_qgroundcontrol_connect_sequence_completes_for_250_vehicles(flavour):
    took, vehicles = connect_all(free_udp_port(), 250, flavour)
    print(f"{flavour}: QGroundControl connect sequence for 250 vehicles in {took:.2f} s")
    for v in vehicles.values():
        assert v.caps & M.MAV_PROTOCOL_CAPABILITY_MAVLINK2 and v.caps & M.MAV_PROTOCOL_CAPABILITY_FTP
        assert v.param_count == len(v.params) and v.param_count > 10
        assert v.counts == {"mission": 0, "fence": 0, "rally": 0}
        assert len(v.modes) == v.modes[1].number_modes
        if flavour == "px4":
            assert v.max_proto == 200
    print(f"{flavour}: every vehicle answered all {len(STEPS) - 1} steps")


if __name__ == "__main__":
    import argparse
    ap = argparse.ArgumentParser()
    ap.add_argument("--vehicles", type=int, default=250)
    ap.add_argument("--flavour", default="ardupilot")
    a = ap.parse_args()
    took, _ = connect_all(free_udp_port(), a.vehicles, a.flavour)
    print(f"{a.flavour}: QGroundControl connect sequence for {a.vehicles} vehicles in {took:.2f} s")
    sys.exit(0)
