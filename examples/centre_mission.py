#!/usr/bin/env python3
"""Formation mission, way (c): one mission for the whole formation.

The waypoints are the path of the formation centre; the shape comes from
the library (FORM_ID, -1 = the configured formation). Every vehicle gets
FORM_CENTRE = 1 and the same centre path; one MISSION_START to system 0
starts them together, and each slot is the centre's point on the path plus
its own place in the (time-varying) shape. Exits 0 when every vehicle has
reached the last waypoint, printing distances to the slots on the way.

    swarmgate sitl &
    python3 examples/centre_mission.py
"""

import argparse
import sys
import time

from swarm_link import M, Swarm, offset, waypoint

HOME = (47.397742, 8.545594)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--connect", default="udpin:0.0.0.0:14550")
    ap.add_argument("--vehicles", type=int, default=5)
    ap.add_argument("--formation-id", type=int, default=-1)
    ap.add_argument("--speed", type=float, default=1.0, help="speed of the formation centre, m/s")
    ap.add_argument("--timeout", type=float, default=240.0)
    a = ap.parse_args()
    sw = Swarm(a.connect, a.vehicles)
    path = [(0, 0), (30, 0), (30, 30)]
    for s in sw.sysids:
        sw.set_param(s, "FORM_ID", a.formation_id, M.MAV_PARAM_TYPE_INT32)
        sw.set_param(s, "FORM_CENTRE", 1, M.MAV_PARAM_TYPE_INT32)
        items = [waypoint(s, 0, *HOME)]
        items.append(M.MAVLink_mission_item_int_message(
            s, 1, 1, M.MAV_FRAME_MISSION, M.MAV_CMD_DO_CHANGE_SPEED, 0, 1, 1, a.speed, -1, 0, 0, 0, 0))
        for n, e in path:
            items.append(waypoint(s, len(items), *offset(HOME, n, e)))
        r = sw.upload(s, items)
        if r != M.MAV_MISSION_ACCEPTED:
            print(f"vehicle {s} refused the mission: result {r}")
            return 1
    last = len(items) - 1
    sw.launch()
    sw.command_all(M.MAV_CMD_MISSION_START, 0, 0)
    print("formation-centre mission started on every vehicle at once")
    done = set()
    end = time.time() + a.timeout
    next_print = 0
    while time.time() < end and len(done) < sw.n:
        m = sw.wait(["MISSION_ITEM_REACHED"], timeout=0.5)
        if m is not None and m.seq == last:
            done.add(m.get_srcSystem())
        if time.time() >= next_print:
            next_print = time.time() + 3
            d = sw.distances(window=0.5)
            print("distance to slot: " + " ".join(f"{s}:{v:.2f}" for s, v in sorted(d.items())), flush=True)
    if len(done) == sw.n:
        print("the formation flew the centre path")
        return 0
    print(f"timed out: finished {sorted(done)}")
    return 1


if __name__ == "__main__":
    sys.exit(main())
