"""A geofence through the mission protocol (mission_type FENCE) with
pymavlink 2.4.50: uploaded and downloaded equal, and a vehicle that flies
out of it runs FENCE_ACTION."""

import time

import pytest
from pymavlink import mavutil

M = mavutil.mavlink
HOME = (47.397742, 8.545594)


def offset(north, east):
    lat = HOME[0] + north / 111_320.0
    lon = HOME[1] + east / (111_320.0 * 0.6770)
    return int(lat * 1e7), int(lon * 1e7)


def fence_items(sysid):
    # a 15 m inclusion circle around home and a 4-vertex exclusion square
    items = [(M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, 15.0, *offset(0, 0))]
    for n, e in [(-3, 6), (3, 6), (3, 9), (-3, 9)]:
        items.append((M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION, 4.0, *offset(n, e)))
    return items


def upload(sitl, sysid, items, mtype):
    sitl.drain()
    sitl.gcs.mav.mission_count_send(sysid, 1, len(items), mtype)
    while True:
        m = sitl.recv(["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"],
                      cond=lambda m: m.get_srcSystem() == sysid)
        if m.get_type() == "MISSION_ACK":
            assert m.mission_type == mtype
            return m.type
        cmd, p1, x, y = items[m.seq]
        sitl.gcs.mav.mission_item_int_send(sysid, 1, m.seq, M.MAV_FRAME_GLOBAL_INT, cmd, 0, 1,
                                           p1, 0, 0, 0, x, y, 0, mtype)


def download(sitl, sysid, mtype):
    sitl.drain()
    sitl.gcs.mav.mission_request_list_send(sysid, 1, mtype)
    n = sitl.recv("MISSION_COUNT", cond=lambda m: m.get_srcSystem() == sysid and m.mission_type == mtype).count
    out = []
    for seq in range(n):
        sitl.gcs.mav.mission_request_int_send(sysid, 1, seq, mtype)
        it = sitl.recv("MISSION_ITEM_INT", cond=lambda m: m.get_srcSystem() == sysid and m.seq == seq)
        out.append((it.command, it.param1, it.x, it.y))
    sitl.gcs.mav.mission_ack_send(sysid, 1, M.MAV_MISSION_ACCEPTED, mtype)
    return out


# Five vehicles at 4x: the greedy agents (the test build's rollouts cost
# about 4 ms a decision, near a core here).
@pytest.mark.sitl_args("--speedup", "4", "--rollout-horizon", "0")
def test_uploaded_fence_comes_back_equal_and_flying_out_runs_the_action(sitl):
    sitl.recv("HEARTBEAT")
    items = fence_items(1)
    assert upload(sitl, 1, items, M.MAV_MISSION_TYPE_FENCE) == M.MAV_MISSION_ACCEPTED
    assert download(sitl, 1, M.MAV_MISSION_TYPE_FENCE) == items
    # A bad fence (two-vertex polygon) is refused and the stored one stays.
    bad = [(M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, 2.0, *offset(0, 0))] * 2
    assert upload(sitl, 1, bad, M.MAV_MISSION_TYPE_FENCE) == M.MAV_MISSION_INVALID_PARAM1
    assert download(sitl, 1, M.MAV_MISSION_TYPE_FENCE) == items
    for name, v in [(b"FENCE_ENABLE", 1), (b"FENCE_ACTION", 3), (b"FORM_ORIG_N", 40)]:
        sitl.gcs.mav.param_set_send(1, 1, name, float(v), M.MAV_PARAM_TYPE_REAL32)
        sitl.recv("PARAM_VALUE", cond=lambda m, n=name: m.get_srcSystem() == 1 and m.param_id == n.decode())
    for cmd, params in [(M.MAV_CMD_DO_SET_MODE, (1, 4)), (M.MAV_CMD_COMPONENT_ARM_DISARM, (1,)),
                        (M.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, 0, 0, 0, 8))]:
        assert sitl.command(1, cmd, *params).result == M.MAV_RESULT_ACCEPTED
    sitl.recv("GLOBAL_POSITION_INT", timeout=15, cond=lambda m: m.get_srcSystem() == 1 and m.relative_alt > 7500)
    assert sitl.command(1, M.MAV_CMD_DO_SET_MODE, 1, 23).result == M.MAV_RESULT_ACCEPTED
    t = sitl.recv("STATUSTEXT", timeout=20, cond=lambda m: m.get_srcSystem() == 1 and "Fence breach" in m.text)
    assert "inclusion" in t.text and "LOITER" in t.text, t.text
    hb = sitl.recv("HEARTBEAT", timeout=5, cond=lambda m: m.get_srcSystem() == 1 and m.custom_mode == 5)
    assert hb.custom_mode == 5
