"""MAVSDK 4.1.0 (the native binding) against `swarmgate sitl`: connect,
telemetry position, a parameter, arm, take-off, mission_raw upload and
download, go to a location, in both autopilot flavours."""

import contextlib
import signal
import subprocess
import time

import pytest
from mavsdk import ComponentType, Configuration, ConnectionResult, Mavsdk
from mavsdk.plugins.action import Action
from mavsdk.plugins.mission_raw import MissionItem, MissionRaw
from mavsdk.plugins.param import Param
from mavsdk.plugins.telemetry import Telemetry

from conftest import BIN, free_udp_port

LAT, LON = 47.397742, 8.545594


def wait_for(pred, timeout, what):
    end = time.time() + timeout
    while time.time() < end:
        v = pred()
        if v:
            return v
        time.sleep(0.1)
    raise AssertionError(f"timed out waiting for {what}")


@contextlib.contextmanager
def mavsdk_and_sitl(vehicles, flavour, sysid):
    """A MAVSDK ground station and `swarmgate sitl --speedup 2` sending to
    it; yields system `sysid` once connected; the SITL must stop cleanly."""
    port = free_udp_port()
    mav = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    assert mav.add_any_connection(f"udpin://127.0.0.1:{port}") == ConnectionResult.SUCCESS
    sitl = subprocess.Popen([BIN, "sitl", "--vehicles", str(vehicles), "--flavour", flavour, "--speedup", "2",
                             "--endpoint", f"udpout:127.0.0.1:{port}"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        wait_for(lambda: mav.system_count() >= vehicles, 10, f"{vehicles} systems")
        system = [s for s in mav.get_systems() if s.get_system_id() == sysid][0]
        wait_for(system.is_connected, 5, "connection")
        yield system
    finally:
        sitl.send_signal(signal.SIGINT)
        _, err = sitl.communicate(timeout=10)
        mav.destroy()
    assert sitl.returncode == 0, err


@pytest.mark.parametrize("flavour", ["px4", "ardupilot"])
def test_mavsdk_flies_one_vehicle(flavour):
    with mavsdk_and_sitl(2, flavour, 2) as system:
        telemetry, action, param, mission = Telemetry(system), Action(system), Param(system), MissionRaw(system)
        pos = wait_for(lambda: (lambda p: p if abs(p.latitude_deg - LAT) < 1e-3 else None)(telemetry.position()),
                       10, "a position")
        assert abs(pos.longitude_deg - LON) < 1e-3
        param.set_param_float("MPC_XY_CRUISE", 6.0)
        assert param.get_param_float("MPC_XY_CRUISE") == pytest.approx(6.0)
        # The Action plugin's return altitude (PX4's RTL_RETURN_ALT).
        action.set_return_to_launch_altitude(20.0)
        assert action.get_return_to_launch_altitude() == pytest.approx(20.0)
        items = [MissionItem(seq=i, frame=6, command=16, current=int(i == 0), autocontinue=1, param2=2.0,
                             x=int((LAT + i * 1e-4) * 1e7), y=int(LON * 1e7), z=10.0, mission_type=0)
                 for i in range(3)]
        mission.upload_mission(items)
        got = mission.download_mission()
        assert [i.x for i in got] == [i.x for i in items]
        if flavour == "ardupilot":
            # MAVSDK takes ArduPilot's take-off altitude from param7 in GUIDED.
            action.set_takeoff_altitude(5.0)
        else:
            param.set_param_float("MIS_TAKEOFF_ALT", 5.0)
        action.arm()
        wait_for(telemetry.armed, 5, "armed")
        action.takeoff()
        wait_for(lambda: telemetry.position().relative_altitude_m > 4.5, 20, "altitude 5 m")
        # Go to a point 33 m north at 8 m above home: MAVSDK switches to
        # Hold (PX4) or GUIDED (ArduPilot), then sends DO_REPOSITION.
        here = telemetry.position()
        home_amsl = here.absolute_altitude_m - here.relative_altitude_m
        action.goto_location(LAT + 3e-4, LON, home_amsl + 8.0, 0.0)
        there = wait_for(lambda: (lambda p: p if abs(p.latitude_deg - (LAT + 3e-4)) < 1e-5
                                  and abs(p.relative_altitude_m - 8.0) < 0.3 else None)(telemetry.position()),
                         30, "the go-to location")
        assert abs(there.longitude_deg - LON) < 1e-5


@pytest.mark.parametrize("flavour", ["px4", "ardupilot"])
def test_mavsdk_offboard_flies_velocity_then_position_setpoints(flavour):
    """MAVSDK's offboard plugin as its examples use it: a setpoint first,
    start (OFFBOARD on PX4, GUIDED on ArduPilot), a velocity, then a
    position in the local NED frame, then stop."""
    from mavsdk.plugins.offboard import Offboard, PositionNedYaw, VelocityNedYaw

    with mavsdk_and_sitl(1, flavour, 1) as system:
        telemetry, action, offboard = Telemetry(system), Action(system), Offboard(system)
        wait_for(lambda: abs(telemetry.position().latitude_deg - LAT) < 1e-3, 10, "a position")
        if flavour == "ardupilot":
            action.set_takeoff_altitude(5.0)
        else:
            Param(system).set_param_float("MIS_TAKEOFF_ALT", 5.0)
        action.arm()
        wait_for(telemetry.armed, 5, "armed")
        action.takeoff()
        wait_for(lambda: telemetry.position().relative_altitude_m > 4.8, 20, "altitude 5 m")
        start = telemetry.position_velocity_ned().position
        offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
        offboard.start()
        offboard.set_velocity_ned(VelocityNedYaw(2.0, -1.0, 0.0, 0.0))
        wait_for(lambda: (lambda v: abs(v.north_m_s - 2.0) < 0.05 and abs(v.east_m_s + 1.0) < 0.05)(
            telemetry.velocity_ned()), 20, "2 m/s north, 1 m/s west")
        goal = (start.north_m + 10.0, start.east_m + 15.0, -8.0)
        offboard.set_position_ned(PositionNedYaw(*goal, 0.0))

        def there():
            p = telemetry.position_velocity_ned()
            return (abs(p.position.north_m - goal[0]) < 0.1 and abs(p.position.east_m - goal[1]) < 0.1
                    and abs(p.position.down_m - goal[2]) < 0.2 and abs(p.velocity.north_m_s) < 0.05)
        wait_for(there, 40, f"the position setpoint {goal}")
        offboard.stop()


@pytest.mark.parametrize("flavour", ["px4", "ardupilot"])
def test_mavsdk_mission_plugin_uploads_starts_and_finishes_a_mission(flavour):
    """MAVSDK's Mission plugin (not mission_raw): a three-waypoint plan with
    a speed, uploaded, started after take-off, flown to the end."""
    from mavsdk.plugins.mission import Mission, MissionItem, MissionPlan

    nan = float("nan")

    def item(lat, lon):
        return MissionItem(latitude_deg=lat, longitude_deg=lon, relative_altitude_m=10.0, speed_m_s=4.0,
                           is_fly_through=True, gimbal_pitch_deg=nan, gimbal_yaw_deg=nan,
                           camera_action=MissionItem.CameraAction.NONE, loiter_time_s=nan,
                           camera_photo_interval_s=nan, acceptance_radius_m=nan, yaw_deg=nan,
                           camera_photo_distance_m=nan, vehicle_action=MissionItem.VehicleAction.NONE)

    with mavsdk_and_sitl(1, flavour, 1) as system:
        mission, action, telemetry = Mission(system), Action(system), Telemetry(system)
        wait_for(lambda: abs(telemetry.position().latitude_deg - LAT) < 1e-3, 10, "a position")
        last = (LAT, LON + 3e-4)
        mission.upload_mission(MissionPlan([item(LAT + 2e-4, LON), item(LAT + 2e-4, LON + 3e-4), item(*last)]))
        if flavour == "ardupilot":
            action.set_takeoff_altitude(10.0)
        else:
            Param(system).set_param_float("MIS_TAKEOFF_ALT", 10.0)
        action.arm()
        action.takeoff()
        wait_for(lambda: telemetry.position().relative_altitude_m > 9.5, 30, "altitude 10 m")
        mission.start_mission()
        wait_for(mission.is_mission_finished, 90, "the mission's end")
        end = telemetry.position()
        # Within the 2 m a waypoint counts as reached at (1e-5 degree is
        # about 1.1 m north, 0.75 m east here).
        assert abs(end.latitude_deg - last[0]) < 2e-5 and abs(end.longitude_deg - last[1]) < 3e-5, end
