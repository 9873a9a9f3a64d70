"""QGroundControl's guided actions, replayed with pymavlink as its
firmware plugins send them (PX4FirmwarePlugin and APMFirmwarePlugin):
take-off, "Go to location", "Change altitude", "Pause" and (ArduPilot)
"Change heading", on one
vehicle of each flavour, checked on the vehicle's own telemetry."""

import math

import pytest
from pymavlink import mavutil

from conftest import Sitl

M = mavutil.mavlink
NAN = float("nan")
# 1e-7 degree of latitude is about 1.1 cm; of longitude here about 0.75 cm.
NORTH_30M = int(30 / 6378137.0 * 180 / math.pi * 1e7)


def ack(sitl, cmd):
    return sitl.recv("COMMAND_ACK", 3, lambda m: m.command == cmd).result


def command_long(sitl, cmd, *p):
    sitl.gcs.mav.command_long_send(1, 1, cmd, 0, *p)
    return ack(sitl, cmd)


def position(sitl, cond, timeout, what):
    try:
        return sitl.recv("GLOBAL_POSITION_INT", timeout, cond)
    except AssertionError:
        last = sitl.recv("GLOBAL_POSITION_INT", 2)
        raise AssertionError(f"{what}: last fix {last}")


@pytest.mark.parametrize("flavour", ["px4", "ardupilot"])
def test_qgroundcontrol_guided_actions_fly_as_on_the_autopilot(tmp_path, flavour):
    sitl = Sitl(tmp_path, vehicles=1, extra=("--flavour", flavour, "--speedup", "4"))
    try:
        home = sitl.recv("GLOBAL_POSITION_INT", 10)
        amsl = home.alt / 1000.0
        if flavour == "px4":
            # Take-off first, at AMSL (10 m above the vehicle), then arm
            # once it is accepted.
            assert command_long(sitl, M.MAV_CMD_NAV_TAKEOFF, -1, 0, 0, NAN, NAN, NAN, amsl + 10) == 0
            assert command_long(sitl, M.MAV_CMD_COMPONENT_ARM_DISARM, 1, 0, 0, 0, 0, 0, 0) == 0
        else:
            # GUIDED, arm, then the take-off height above home.
            assert command_long(sitl, M.MAV_CMD_DO_SET_MODE, 1, 4, 0, 0, 0, 0, 0) == 0
            assert command_long(sitl, M.MAV_CMD_COMPONENT_ARM_DISARM, 1, 0, 0, 0, 0, 0, 0) == 0
            assert command_long(sitl, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10) == 0
        position(sitl, lambda m: abs(m.relative_alt - 10000) < 200, 20, "take-off to 10 m")
        # Go to location: 30 m north, at the vehicle's AMSL altitude.
        here = sitl.recv("GLOBAL_POSITION_INT", 2)
        lat, lon = here.lat + NORTH_30M, here.lon
        if flavour == "px4":
            # PX4FirmwarePlugin: COMMAND_LONG, degrees as floats.
            r = command_long(sitl, M.MAV_CMD_DO_REPOSITION, -1, M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0, NAN,
                             lat * 1e-7, lon * 1e-7, here.alt / 1000.0)
        else:
            # APMFirmwarePlugin with COMMAND_INT advertised.
            sitl.gcs.mav.command_int_send(1, 1, M.MAV_FRAME_GLOBAL, M.MAV_CMD_DO_REPOSITION, 0, 0, -1,
                                          M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0, NAN, lat, lon,
                                          here.alt / 1000.0)
            r = ack(sitl, M.MAV_CMD_DO_REPOSITION)
        assert r == M.MAV_RESULT_ACCEPTED
        # float32 degrees carry about 0.4 m here. Stopped is within a step
        # of the action set's velocities (a_max dt = 0.2 m/s): the agents
        # hold a point by stepping between neighbouring ones (the rollout
        # agents, on by default, keep the slot within about a centimetre).
        position(sitl, lambda m: abs(m.lat - lat) < 60 and abs(m.lon - lon) < 60 and abs(m.vx) < 25, 30,
                 "the go-to location")
        # Change altitude by +5 m.
        if flavour == "px4":
            r = command_long(sitl, M.MAV_CMD_DO_REPOSITION, -1, M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0, NAN,
                             NAN, NAN, amsl + 15)
            assert r == M.MAV_RESULT_ACCEPTED
        else:
            # Only x/y/z valid, as an offset from where the vehicle is.
            sitl.gcs.mav.set_position_target_local_ned_send(0, 1, 1, M.MAV_FRAME_LOCAL_OFFSET_NED, 0xFFF8,
                                                            0, 0, -5.0, 0, 0, 0, 0, 0, 0, 0, 0)
        position(sitl, lambda m: abs(m.relative_alt - 15000) < 200 and abs(m.lat - lat) < 60, 20,
                 "15 m, still there")
        if flavour == "ardupilot":
            # Change heading to face east: APMFirmwarePlugin turns by the
            # difference from the heading it shows, relative, at
            # ATC_RATE_Y_MAX (0 when the vehicle has no such parameter).
            now = sitl.recv("GLOBAL_POSITION_INT", 2).hdg / 100.0
            diff = (90.0 - now + 180.0) % 360.0 - 180.0
            r = command_long(sitl, M.MAV_CMD_CONDITION_YAW, abs(diff), 0, 1 if diff > 0 else -1, 1, 0, 0, 0)
            assert r == M.MAV_RESULT_ACCEPTED
            position(sitl, lambda m: abs(m.hdg - 9000) < 100, 10, "facing east")
        if flavour == "px4":
            # Pause mid-flight: all NaN stops the vehicle where it can.
            r = command_long(sitl, M.MAV_CMD_DO_REPOSITION, -1, M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0, NAN,
                             home.lat * 1e-7, home.lon * 1e-7, amsl + 15)
            assert r == M.MAV_RESULT_ACCEPTED
            position(sitl, lambda m: m.vx < -200, 20, "flying back")
            r = command_long(sitl, M.MAV_CMD_DO_REPOSITION, -1, M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0, NAN,
                             NAN, NAN, NAN)
            assert r == M.MAV_RESULT_ACCEPTED
            # The agent holds a point with its discrete accelerations, so
            # "stopped" is within a few tenths of a m/s of rest.
            stop = position(sitl, lambda m: abs(m.vx) < 40 and abs(m.vy) < 40, 20, "a stop")
            assert stop.lat - home.lat > NORTH_30M // 10, "flew on home instead of pausing"
            sitl.drain()
            later = sitl.recv("GLOBAL_POSITION_INT", 10, lambda m: m.time_boot_ms > stop.time_boot_ms + 10000)
            assert abs(later.lat - stop.lat) < 100, f"drifted from the stop: {stop} -> {later}"
    finally:
        code = sitl.stop()
    assert code == 0, sitl.output()[-3000:]
