"""MAVProxy 1.8.75 headless against `swarmgate sitl`: the commands a user
types (`param show`, `wp load`/`wp list`, `mode`, `arm throttle`,
`takeoff`), piped to its stdin as the client transcripts were recorded."""

import re
import subprocess

from conftest import BIN, free_udp_port, library_index, mavproxy_session

WPL = """QGC WPL 110
0\t1\t0\t16\t0\t0\t0\t0\t47.397742\t8.545594\t488.0\t1
1\t0\t3\t22\t0\t0\t0\t0\t47.397742\t8.545594\t10.0\t1
2\t0\t3\t16\t0\t2\t0\t0\t47.398000\t8.545594\t10.0\t1
3\t0\t3\t16\t0\t2\t0\t0\t47.398000\t8.546000\t10.0\t1
4\t0\t3\t20\t0\t0\t0\t0\t0\t0\t0\t1
"""


def session_with_sitl(tmp_path, args, script):
    """`swarmgate sitl ARGS` sending to MAVProxy, which types `script`;
    returns what MAVProxy printed once the SITL has stopped cleanly."""
    port = free_udp_port()
    sitl = subprocess.Popen([BIN, "sitl", *args, "--endpoint", f"udpout:127.0.0.1:{port}"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        out = mavproxy_session(f"udpin:127.0.0.1:{port}", script, tmp_path)
    finally:
        sitl.send_signal(2)
        _, err = sitl.communicate(timeout=10)
    print(out)
    assert sitl.returncode == 0, err
    return out


def test_mavproxy_session(tmp_path):
    (tmp_path / "m.wpl").write_text(WPL)
    script = [
        (8, "param show SYSID_THISMAV"),
        (1, "param set MPC_XY_CRUISE 4.5"),
        (1, "param show MPC_XY_CRUISE"),
        (1, "wp load m.wpl"),
        (3, "wp list"),
        (2, "mode GUIDED"),
        (1, "arm throttle"),
        (2, "takeoff 10"),
        (5, f"param set FORM_ID {library_index('figure-eight-5')}"),
        (1, "mode FOLLOW"),
        (3, "mode AUTO"),
        (3, "vehicle 2"),
        (3, "param show SYSID_THISMAV"),
        (1, "vehicle 3"),
        (3, "param show SYSID_THISMAV"),
        (2, "exit"),
    ]
    out = session_with_sitl(tmp_path, ["--vehicles", "3"], script)
    # Parameters came by MAVLink FTP (@PARAM/param.pck), for vehicle 1 and
    # again for vehicles 2 and 3 after `vehicle N`: every vehicle's.
    got = re.findall(r"Received (\d+) parameters \(ftp\)", out)
    assert len(got) >= 3 and int(got[0]) >= 10, out
    # Integers come as integers from param.pck.
    assert re.search(r"SYSID_THISMAV\s+1\s", out), out
    assert "MPC_XY_CRUISE    4.5" in out
    assert "Got MISSION_ACK: TYPE_MISSION: ACCEPTED" in out
    assert "Requesting 5 waypoints" in out and "47.3980000000 8.5460000000" in out
    assert "Got COMMAND_ACK: DO_SET_MODE: ACCEPTED" in out
    assert "Got COMMAND_ACK: COMPONENT_ARM_DISARM: ACCEPTED" in out
    assert "Got COMMAND_ACK: NAV_TAKEOFF: ACCEPTED" in out
    assert "FOLLOW> Mode FOLLOW" in out
    assert "AUTO>" in out
    assert re.search(r"SYSID_THISMAV\s+2\s", out), out
    assert re.search(r"SYSID_THISMAV\s+3\s", out), out
    # The geofence sensor is healthy: MAVProxy reports no breach.
    assert "breach" not in out.lower()


def test_mavproxy_guided_flies_to_a_location(tmp_path):
    """`guided LAT LON ALT` in GUIDED, both ways MAVProxy sends it: as
    DO_REPOSITION (its default) and, with guided_use_reposition off, as
    ArduPilot's guided waypoint (a MISSION_ITEM_INT with current 2). The
    vehicle flies to each and holds (read back from the run's .tlog)."""
    from pymavlink import mavutil

    tlog = tmp_path / "run.tlog"
    script = [
        (6, "mode GUIDED"),
        (1, "arm throttle"),
        (2, "takeoff 10"),
        (5, "guided 47.398000 8.545900 12"),
        (12, "set guided_use_reposition 0"),
        (1, "guided 47.397900 8.545594 8"),
        (12, "exit"),
    ]
    out = session_with_sitl(tmp_path, ["--vehicles", "1", "--speedup", "2", "--tlog", str(tlog)], script)
    assert "Got COMMAND_ACK: DO_REPOSITION: ACCEPTED" in out, out
    assert "Got MISSION_ACK: TYPE_MISSION: ACCEPTED" in out, out
    log = mavutil.mavlink_connection(str(tlog), dialect="common")
    fixes = []
    while (m := log.recv_match(type="GLOBAL_POSITION_INT")) is not None:
        fixes.append((m.lat, m.lon, m.relative_alt))

    def near(f, lat, lon, alt_mm):
        # 1e-7 degree is about 1 cm north, 0.75 cm east here.
        return abs(f[0] - lat) < 50 and abs(f[1] - lon) < 70 and abs(f[2] - alt_mm) < 300

    assert any(near(f, 473980000, 85459000, 12000) for f in fixes), fixes[-1]
    assert near(fixes[-1], 473979000, 85455940, 8000), fixes[-1]


def test_mavproxy_setyaw_turns_the_vehicle(tmp_path):
    """`setyaw ANGLE RATE MODE` (MAV_CMD_CONDITION_YAW) in GUIDED: the
    heading turns at the rate asked and holds, as the .tlog shows it."""
    from pymavlink import mavutil

    tlog = tmp_path / "run.tlog"
    script = [
        (6, "mode GUIDED"),
        (1, "arm throttle"),
        (2, "takeoff 10"),
        (6, "setyaw 90 30 0"),
        (5, "setyaw 45 0 1"),
        (3, "exit"),
    ]
    out = session_with_sitl(tmp_path, ["--vehicles", "1", "--tlog", str(tlog)], script)
    assert out.count("Got COMMAND_ACK: CONDITION_YAW: ACCEPTED") == 2, out
    log = mavutil.mavlink_connection(str(tlog), dialect="common")
    hdgs = []
    while (m := log.recv_match(type="GLOBAL_POSITION_INT")) is not None:
        hdgs.append(m.hdg)
    # Through 90 (held for the seconds between the two), then 135.
    assert any(abs(h - 9000) < 50 for h in hdgs), hdgs
    assert abs(hdgs[-1] - 13500) < 50, hdgs[-20:]
