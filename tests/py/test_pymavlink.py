"""`swarmgate sitl` driven by pymavlink 2.4.50, as user scripts drive it."""

import math
import subprocess
import sys
import threading
import time

import pytest
from pymavlink import mavutil, mavwp

from conftest import library_index

M = mavutil.mavlink


def test_every_vehicle_heartbeats_with_its_own_sysid(sitl):
    seen = {}
    end = time.time() + 4
    while time.time() < end and len(seen) < sitl.vehicles:
        m = sitl.gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=1)
        if m:
            seen[m.get_srcSystem()] = m
    assert sorted(seen) == list(range(1, sitl.vehicles + 1)), sitl.output()
    for m in seen.values():
        assert m.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA
        assert m.type == M.MAV_TYPE_QUADROTOR
        assert m.get_srcComponent() == 1


def test_parameters_full_list_set_and_errors(sitl):
    sitl.recv("HEARTBEAT")
    sitl.gcs.mav.param_request_list_send(3, 1)
    got = {}
    count = None
    end = time.time() + 5
    while time.time() < end and (count is None or len(got) < count):
        m = sitl.gcs.recv_match(type="PARAM_VALUE", blocking=True, timeout=1)
        if m and m.get_srcSystem() == 3:
            got[m.param_id] = m.param_value
            count = m.param_count
    assert count and len(got) == count, got
    assert got["SYSID_THISMAV"] == 3
    sitl.gcs.mav.param_set_send(3, 1, b"MPC_XY_CRUISE", 6.5, M.MAV_PARAM_TYPE_REAL32)
    m = sitl.recv("PARAM_VALUE", cond=lambda m: m.get_srcSystem() == 3 and m.param_id == "MPC_XY_CRUISE")
    assert m.param_value == pytest.approx(6.5)
    sitl.gcs.mav.param_request_read_send(3, 1, b"WPNAV_SPEED", -1)
    m = sitl.recv("PARAM_VALUE", cond=lambda m: m.param_id == "WPNAV_SPEED")
    assert m.param_value == pytest.approx(650.0)
    sitl.gcs.mav.param_set_send(3, 1, b"NOT_A_PARAM", 1.0, M.MAV_PARAM_TYPE_REAL32)
    e = sitl.recv("PARAM_ERROR", cond=lambda m: m.get_srcSystem() == 3)
    assert e.error == M.MAV_PARAM_ERROR_DOES_NOT_EXIST
    sitl.gcs.mav.param_set_send(3, 1, b"FORM_ORIG_N", float("nan"), M.MAV_PARAM_TYPE_REAL32)
    m = sitl.recv("PARAM_VALUE", cond=lambda m: m.param_id == "FORM_ORIG_N")
    assert m.param_value == 0.0


def test_mission_upload_download_and_refusal(sitl):
    sitl.recv("HEARTBEAT")
    loader = mavwp.MAVWPLoader(target_system=2, target_component=1)
    lat, lon = 47.397742, 8.545594
    for i, (dn, de) in enumerate([(0, 0), (0, 0), (20, 0), (20, 15), (0, 15)]):
        loader.add(M.MAVLink_mission_item_int_message(
            2, 1, i, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_WAYPOINT, 0, 1,
            0, 0, 0, 0, int((lat + dn / 111111.0) * 1e7), int((lon + de / 75000.0) * 1e7), 10.0))
    sitl.gcs.mav.mission_count_send(2, 1, loader.count(), M.MAV_MISSION_TYPE_MISSION)
    while True:
        m = sitl.recv(["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"],
                      cond=lambda m: m.get_srcSystem() == 2)
        if m.get_type() == "MISSION_ACK":
            assert m.type == M.MAV_MISSION_ACCEPTED
            break
        sitl.gcs.mav.send(loader.wp(m.seq))
    # Download it back.
    sitl.gcs.mav.mission_request_list_send(2, 1)
    c = sitl.recv("MISSION_COUNT", cond=lambda m: m.get_srcSystem() == 2)
    assert c.count == 5
    items = []
    for s in range(c.count):
        sitl.gcs.mav.mission_request_int_send(2, 1, s)
        items.append(sitl.recv("MISSION_ITEM_INT", cond=lambda m, s=s: m.seq == s))
    sitl.gcs.mav.mission_ack_send(2, 1, M.MAV_MISSION_ACCEPTED)
    assert [i.x for i in items] == [loader.wp(i).x for i in range(5)]
    # An item with a command the vehicle cannot fly is refused; the plan stays.
    sitl.gcs.mav.mission_count_send(2, 1, 2, M.MAV_MISSION_TYPE_MISSION)
    sitl.recv("MISSION_REQUEST_INT", cond=lambda m: m.seq == 0)
    sitl.gcs.mav.send(loader.wp(0))
    sitl.recv("MISSION_REQUEST_INT", cond=lambda m: m.seq == 1)
    sitl.gcs.mav.mission_item_int_send(2, 1, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                       M.MAV_CMD_DO_SET_SERVO, 0, 1, 0, 0, 0, 0, 0, 0, 0)
    a = sitl.recv("MISSION_ACK", cond=lambda m: m.get_srcSystem() == 2)
    assert a.type == M.MAV_MISSION_UNSUPPORTED
    sitl.gcs.mav.mission_request_list_send(2, 1)
    assert sitl.recv("MISSION_COUNT", cond=lambda m: m.get_srcSystem() == 2).count == 5


def test_commands_arm_takeoff_and_results(sitl):
    sitl.recv("HEARTBEAT")
    assert sitl.command(1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10).result == M.MAV_RESULT_FAILED
    assert sitl.command(1, M.MAV_CMD_DO_SET_MODE, 1, 4).result == M.MAV_RESULT_ACCEPTED
    assert sitl.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
    assert sitl.command(1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5).result == M.MAV_RESULT_ACCEPTED
    assert sitl.command(1, M.MAV_CMD_DO_SET_SERVO, 1, 1500).result == M.MAV_RESULT_UNSUPPORTED
    hb = sitl.recv("HEARTBEAT", cond=lambda m: m.get_srcSystem() == 1 and m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
    assert hb.custom_mode == 4
    p = sitl.recv("GLOBAL_POSITION_INT", timeout=10, cond=lambda m: m.get_srcSystem() == 1 and m.relative_alt > 4500)
    assert abs(p.lat - 473977420) < 100


def test_a_script_waiting_for_a_gps_fix_gets_one_where_the_vehicle_is(sitl):
    # mavutil's own wait_gps_fix (no timeout of its own): VFR_HUD, then
    # GPS_RAW_INT with a 3D fix, a latitude and a height.
    fixed = threading.Event()
    threading.Thread(target=lambda: (sitl.gcs.wait_gps_fix(), fixed.set()), daemon=True).start()
    assert fixed.wait(10), "wait_gps_fix did not return"
    one = lambda m: m.get_srcSystem() == 2
    g = sitl.recv("GPS_RAW_INT", cond=one)
    p = sitl.recv("GLOBAL_POSITION_INT", cond=one)
    assert g.fix_type == M.GPS_FIX_TYPE_3D_FIX and g.satellites_visible >= 6 and g.eph < 200
    assert (g.lat, g.lon, g.alt) == (p.lat, p.lon, p.alt)
    assert g.vel == 0 and g.cog == 65535  # at rest: no course
    h = sitl.recv("VFR_HUD", cond=one)
    assert h.groundspeed == 0 and h.throttle == 0 and abs(h.alt - p.alt / 1000) < 0.01
    # In the air, moving: the same speed and course in all three.
    assert sitl.command(2, M.MAV_CMD_DO_SET_MODE, 1, 4).result == M.MAV_RESULT_ACCEPTED
    assert sitl.command(2, M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
    assert sitl.command(2, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5).result == M.MAV_RESULT_ACCEPTED
    sitl.recv("GLOBAL_POSITION_INT", timeout=10, cond=lambda m: one(m) and m.relative_alt > 4900)
    # East at 2 m/s, streamed as a script does (GUID_TIMEOUT ends a lone one).
    seen = {}
    end = time.time() + 15
    while time.time() < end and len(seen) < 2:
        sitl.gcs.mav.set_position_target_local_ned_send(
            0, 2, 1, M.MAV_FRAME_LOCAL_NED, 0b110111000111, 0, 0, 0, 0, 2.0, 0, 0, 0, 0, 0, 0)
        m = sitl.gcs.recv_match(type=["GPS_RAW_INT", "VFR_HUD"], blocking=True, timeout=0.2)
        if m is not None and one(m) and (m.vel > 190 if m.get_type() == "GPS_RAW_INT" else m.groundspeed > 1.9):
            seen[m.get_type()] = m
    assert len(seen) == 2, (seen, sitl.output()[-2000:])
    g, h = seen["GPS_RAW_INT"], seen["VFR_HUD"]
    assert abs(g.cog - 9000) < 300, g  # flying east
    assert abs(h.heading - 90) <= 3 and h.throttle > 0 and abs(h.airspeed - h.groundspeed) < 1e-6


def test_legacy_stream_requests_set_ardupilots_stream_groups(sitl):
    # What MAVProxy sends each vehicle on connecting: every group at 4 Hz;
    # here 10 Hz, then the ATTITUDE group (EXTRA1) stopped.
    def rates(secs):
        n = {}
        sitl.drain()
        end = time.time() + secs
        while time.time() < end:
            m = sitl.gcs.recv_match(blocking=True, timeout=0.1)
            if m is not None and m.get_srcSystem() == 1:
                n[m.get_type()] = n.get(m.get_type(), 0) + 1
        return {k: v / secs for k, v in n.items()}

    sitl.recv("HEARTBEAT")
    sitl.gcs.mav.request_data_stream_send(1, 1, M.MAV_DATA_STREAM_ALL, 10, 1)
    time.sleep(0.5)
    r = rates(3.0)
    for name in ["ATTITUDE", "GLOBAL_POSITION_INT", "LOCAL_POSITION_NED", "SYS_STATUS", "GPS_RAW_INT", "VFR_HUD"]:
        assert 8 <= r.get(name, 0) <= 12, (name, r)
    assert r.get("HEARTBEAT", 0) <= 2, r  # in no group
    sitl.gcs.mav.request_data_stream_send(1, 1, M.MAV_DATA_STREAM_EXTRA1, 0, 0)
    time.sleep(0.5)
    r = rates(2.0)
    assert r.get("ATTITUDE", 0) == 0, r
    assert 8 <= r.get("GLOBAL_POSITION_INT", 0) <= 12, r


# Five vehicles at 4x: the greedy agents (the test build's rollouts cost
# about 4 ms a decision, near a core here).
@pytest.mark.sitl_args("--speedup", "4", "--rollout-horizon", "0")
def test_library_formation_converges(sitl):
    """FORM_ID picks a formation, DO_SET_MODE FOLLOW (23) to system 0 starts
    all vehicles at once; distances to the slots come from telemetry."""
    sitl.recv("HEARTBEAT")
    fid = library_index("figure-eight-5")
    for s in range(1, 6):
        sitl.gcs.mav.param_set_send(s, 1, b"FORM_ID", float(fid), M.MAV_PARAM_TYPE_INT32)
        sitl.recv("PARAM_VALUE", cond=lambda m, s=s: m.get_srcSystem() == s and m.param_id == "FORM_ID")
    acks = {}
    sitl.gcs.mav.command_long_send(0, 0, M.MAV_CMD_DO_SET_MODE, 0, 1, 4, 0, 0, 0, 0, 0)
    sitl.gcs.mav.command_long_send(0, 0, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    sitl.gcs.mav.command_long_send(0, 0, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, 10)
    end = time.time() + 5
    while time.time() < end and len(acks) < 15:
        m = sitl.gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=1)
        if m:
            acks[(m.get_srcSystem(), m.command)] = m.result
    assert len(acks) == 15 and set(acks.values()) == {0}, acks
    sitl.recv("GLOBAL_POSITION_INT", timeout=15, cond=lambda m: m.relative_alt > 9000)
    time.sleep(1.5)
    sitl.drain()
    sitl.gcs.mav.command_long_send(0, 0, M.MAV_CMD_DO_SET_MODE, 0, 1, 23, 0, 0, 0, 0, 0)
    acks = set()
    while len(acks) < 5:
        a = sitl.recv("COMMAND_ACK", cond=lambda m: m.command == M.MAV_CMD_DO_SET_MODE)
        assert a.result == M.MAV_RESULT_ACCEPTED, a
        acks.add(a.get_srcSystem())
    # 40 s of simulation at 4x.
    time.sleep(10)
    sitl.drain()
    pos, tgt = {}, {}
    end = time.time() + 3
    while time.time() < end and (len(pos) < 5 or len(tgt) < 5):
        m = sitl.gcs.recv_match(type=["LOCAL_POSITION_NED", "POSITION_TARGET_LOCAL_NED", "HEARTBEAT"], blocking=True, timeout=1)
        if m is None:
            continue
        if m.get_type() == "HEARTBEAT":
            assert m.custom_mode == 23, m
        elif m.get_type() == "LOCAL_POSITION_NED":
            pos[m.get_srcSystem()] = m
        else:
            tgt[m.get_srcSystem()] = m
    errs = [math.hypot(pos[s].x - tgt[s].x, pos[s].y - tgt[s].y) for s in range(1, 6)]
    # Telemetry of position and target may be up to one stream period apart.
    assert max(errs) < 2.5, errs


def test_tlog_is_readable_by_mavlogdump(sitl):
    sitl.recv("HEARTBEAT")
    sitl.command(2, M.MAV_CMD_REQUEST_MESSAGE, 148)
    assert sitl.stop() == 0
    out = subprocess.run([sys.executable, "-m", "pymavlink.tools.mavlogdump", "--types", "HEARTBEAT,COMMAND_LONG,COMMAND_ACK", sitl.tlog],
                         capture_output=True, text=True)
    if out.returncode != 0:
        # Older layouts ship mavlogdump only as a script.
        out = subprocess.run(["mavlogdump.py", "--types", "HEARTBEAT,COMMAND_LONG,COMMAND_ACK", sitl.tlog], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert "HEARTBEAT" in out.stdout
    assert "COMMAND_LONG" in out.stdout and "COMMAND_ACK" in out.stdout, out.stdout[-2000:]


def test_parameters_and_missions_survive_a_restart_with_a_state_dir(tmp_path):
    from conftest import BIN, Sitl
    state = tmp_path / "state"
    first = tmp_path / "first"
    first.mkdir()
    s = Sitl(first, vehicles=3, extra=("--state", str(state)))
    try:
        s.recv("HEARTBEAT")
        s.gcs.mav.param_set_send(2, 1, b"FORM_ORIG_N", 12.5, M.MAV_PARAM_TYPE_REAL32)
        s.recv("PARAM_VALUE", cond=lambda m: m.get_srcSystem() == 2 and m.param_id == "FORM_ORIG_N")
        items = [M.MAVLink_mission_item_int_message(
            2, 1, i, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_WAYPOINT, 0, 1,
            0, 0, 0, 0, 473977420 + 1000 * i, 85455940, 10.0 + i) for i in range(4)]
        s.gcs.mav.mission_count_send(2, 1, len(items), M.MAV_MISSION_TYPE_MISSION)
        while True:
            m = s.recv(["MISSION_REQUEST_INT", "MISSION_ACK"], cond=lambda m: m.get_srcSystem() == 2)
            if m.get_type() == "MISSION_ACK":
                assert m.type == M.MAV_MISSION_ACCEPTED
                break
            s.gcs.mav.send(items[m.seq])
        time.sleep(0.3)
    finally:
        assert s.stop() == 0
    saved = state / "vehicle-2.json"
    assert saved.exists() and not list(state.glob("*.tmp")), list(state.iterdir())
    second = tmp_path / "second"
    second.mkdir()
    s = Sitl(second, vehicles=3, extra=("--state", str(state)))
    try:
        s.recv("HEARTBEAT")
        s.gcs.mav.param_request_read_send(2, 1, b"FORM_ORIG_N", -1)
        assert s.recv("PARAM_VALUE", cond=lambda m: m.get_srcSystem() == 2
                      and m.param_id == "FORM_ORIG_N").param_value == pytest.approx(12.5)
        s.gcs.mav.param_request_read_send(1, 1, b"FORM_ORIG_N", -1)
        assert s.recv("PARAM_VALUE", cond=lambda m: m.get_srcSystem() == 1
                      and m.param_id == "FORM_ORIG_N").param_value == 0.0
        s.gcs.mav.mission_request_list_send(2, 1)
        c = s.recv("MISSION_COUNT", cond=lambda m: m.get_srcSystem() == 2)
        assert c.count == 4
        got = []
        for i in range(4):
            s.gcs.mav.mission_request_int_send(2, 1, i)
            got.append(s.recv("MISSION_ITEM_INT", cond=lambda m, i=i: m.get_srcSystem() == 2 and m.seq == i))
        s.gcs.mav.mission_ack_send(2, 1, M.MAV_MISSION_ACCEPTED)
        assert [(g.x, g.y, g.z) for g in got] == [(it.x, it.y, it.z) for it in items]
    finally:
        assert s.stop() == 0
    # A damaged state file stops the next start with an error naming it.
    saved.write_text(saved.read_text().replace('"FORM_ORIG_N"', '"NO_SUCH_PARAM"'))
    out = subprocess.run([BIN, "sitl", "--vehicles", "3",
                          "--state", str(state), "--duration", "1", "--endpoint", "udpout:127.0.0.1:9"],
                         capture_output=True, text=True, timeout=30)
    assert out.returncode != 0
    assert "vehicle-2.json" in out.stderr and "NO_SUCH_PARAM" in out.stderr, out.stderr
