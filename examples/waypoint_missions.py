#!/usr/bin/env python3
"""Formation mission, way (b): one waypoint mission per vehicle.

Each vehicle gets its own path (here: the same square, shifted east by its
index), uploaded with the mission protocol. One MISSION_START to system 0
starts every vehicle at the same instant: after the shared FORM_ASSEMBLE
wait, each slot moves along its path at the mission speed
(DO_CHANGE_SPEED item) and the agent tracks it. Exits 0 when every vehicle
has reported MISSION_ITEM_REACHED for its last waypoint.

    swarmgate sitl &
    python3 examples/waypoint_missions.py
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
    ap.add_argument("--speed", type=float, default=2.0, help="mission speed, m/s")
    ap.add_argument("--side", type=float, default=20.0, help="side of the square, m")
    ap.add_argument("--timeout", type=float, default=240.0)
    a = ap.parse_args()
    sw = Swarm(a.connect, a.vehicles)
    last = {}
    for k, s in enumerate(sw.sysids):
        east = (k - (sw.n - 1) / 2) * 3.0
        corners = [(0, 0), (a.side, 0), (a.side, a.side), (0, a.side), (0, 0)]
        items = [waypoint(s, 0, *HOME)]  # item 0: home (ArduPilot habit)
        items.append(M.MAVLink_mission_item_int_message(
            s, 1, 1, M.MAV_FRAME_MISSION, M.MAV_CMD_DO_CHANGE_SPEED, 0, 1, 1, a.speed, -1, 0, 0, 0, 0))
        for n, e in corners:
            items.append(waypoint(s, len(items), *offset(HOME, n, e + east)))
        r = sw.upload(s, items)
        if r != M.MAV_MISSION_ACCEPTED:
            print(f"vehicle {s} refused its mission: result {r}")
            return 1
        last[s] = len(items) - 1
        print(f"vehicle {s}: {len(items)} items stored")
    sw.launch()
    sw.command_all(M.MAV_CMD_MISSION_START, 0, 0)
    print("MISSION_START sent to every vehicle at once")
    done = set()
    end = time.time() + a.timeout
    while time.time() < end and len(done) < sw.n:
        m = sw.wait("MISSION_ITEM_REACHED", timeout=2)
        if m is None:
            continue
        s = m.get_srcSystem()
        print(f"vehicle {s} reached item {m.seq}", flush=True)
        done = {v for v, seqs in sw.reached.items() if last.get(v) in seqs}
    if len(done) == sw.n:
        print("every vehicle flew its mission")
        return 0
    print(f"timed out: finished {sorted(done)}")
    return 1


if __name__ == "__main__":
    sys.exit(main())
