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

With `--agents` the mission goes to the `swarmgate agent` component (191)
of every vehicle instead (gateway mode; the autopilots keep their own
missions), and the script exits 0 once every vehicle has been within
`--reached` m of its slot for 5 s in a row after the start:

    swarmgate sitl --external --endpoint udpin:127.0.0.1:14560 --endpoint udpout:127.0.0.1:14550 &
    for i in 1 2 3 4 5; do swarmgate agent --endpoint udpout:127.0.0.1:14560 --sysid $i & done
    python3 examples/centre_mission.py --agents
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
    ap.add_argument("--agents", action="store_true", help="send the mission to the agents (component 191)")
    ap.add_argument("--reached", type=float, default=1.0, help="with --agents: slot distance that counts as reached, m")
    ap.add_argument("--wait", type=float, default=30.0, help="how long to wait for every vehicle (and agent), s")
    a = ap.parse_args()
    comp = 191 if a.agents else 1
    sw = Swarm(a.connect, a.vehicles, timeout=a.wait, component=comp)
    path = [(0, 0), (30, 0), (30, 30)]
    for s in sw.sysids:
        sw.set_param(s, "FORM_ID", a.formation_id, M.MAV_PARAM_TYPE_INT32)
        sw.set_param(s, "FORM_CENTRE", 1, M.MAV_PARAM_TYPE_INT32)
        items = [waypoint(s, 0, *HOME, comp=comp)]
        items.append(M.MAVLink_mission_item_int_message(
            s, comp, 1, M.MAV_FRAME_MISSION, M.MAV_CMD_DO_CHANGE_SPEED, 0, 1, 1, a.speed, -1, 0, 0, 0, 0))
        for n, e in path:
            items.append(waypoint(s, len(items), *offset(HOME, n, e), comp=comp))
        r = sw.upload(s, items)
        if r != M.MAV_MISSION_ACCEPTED:
            print(f"vehicle {s} refused the mission: result {r}")
            return 1
    last = len(items) - 1
    sw.launch()
    sw.start_all()
    print("formation-centre mission started on every " + ("agent" if a.agents else "vehicle") + " at once",
          flush=True)
    if a.agents:
        return reached(sw, a)
    done = set()
    end = time.time() + a.timeout
    next_print = 0
    while time.time() < end and len(done) < sw.n:
        sw.wait(["MISSION_ITEM_REACHED"], timeout=0.5)
        done = {v for v, seqs in sw.reached.items() if last in seqs}
        if time.time() >= next_print:
            next_print = time.time() + 3
            d = sw.distances(window=0.5)
            print("distance to slot: " + " ".join(f"{s}:{v:.2f}" for s, v in sorted(d.items())), flush=True)
    if len(done) == sw.n:
        print("the formation flew the centre path")
        return 0
    print(f"timed out: finished {sorted(done)}")
    return 1


def reached(sw, a):
    """Gateway mode: the agents send no MISSION_ITEM_REACHED (the
    autopilot's mission is not theirs); the formation is reached when every
    vehicle has stayed within --reached m of its slot for 5 s."""
    end = time.time() + a.timeout
    since = None
    while time.time() < end:
        d = sw.distances(window=1.0)
        print("distance to slot: " + " ".join(f"{s}:{v:.2f}" for s, v in sorted(d.items())), flush=True)
        ok = len(d) == sw.n and max(d.values()) < a.reached
        since = (since or time.time()) if ok else None
        if since and time.time() - since >= 5:
            print(f"formation reached: every vehicle within {a.reached} m of its slot for 5 s", flush=True)
            return 0
    print(f"timed out after {a.timeout} s: the formation was not reached", flush=True)
    return 1


if __name__ == "__main__":
    sys.exit(main())
