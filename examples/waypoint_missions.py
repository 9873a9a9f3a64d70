#!/usr/bin/env python3
"""Formation mission, way (b): one waypoint mission per vehicle.

Each vehicle gets its own path (here: a square, or with --path zigzag a
zig-zag of 44-degree corners, shifted east by the vehicle's index),
uploaded with the mission protocol. One MISSION_START to system 0 starts
every vehicle at the same instant: after the shared FORM_ASSEMBLE wait,
each slot moves along its path at up to the mission speed (DO_CHANGE_SPEED
item), rounding the corners within MPC_ACC_HOR, and the agent tracks it.
While they fly it prints each vehicle's distance to its slot
(LOCAL_POSITION_NED against POSITION_TARGET_LOCAL_NED), mean and worst.
Exits 0 when every vehicle has reported MISSION_ITEM_REACHED for its last
waypoint (and, with --max-error M, stayed within M metres of its slot).

    swarmgate sitl &
    python3 examples/waypoint_missions.py
    python3 examples/waypoint_missions.py --path zigzag --speed 4.5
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
    ap.add_argument("--path", choices=["square", "zigzag"], default="square")
    ap.add_argument("--max-error", type=float, default=None,
                    help="fail when a vehicle gets further than this from its slot, m")
    ap.add_argument("--timeout", type=float, default=240.0)
    a = ap.parse_args()
    sw = Swarm(a.connect, a.vehicles)
    last = {}
    for k, s in enumerate(sw.sysids):
        east = (k - (sw.n - 1) / 2) * 3.0
        if a.path == "square":
            corners = [(0, 0), (a.side, 0), (a.side, a.side), (0, a.side), (0, 0)]
        else:
            corners = [(0, 0), (25, 10), (0, 20), (25, 30), (0, 40), (30, 60)]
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
    # The slots set off together after FORM_ASSEMBLE seconds at the first
    # waypoint (vehicle time, which runs faster with --speedup); distances
    # count from then on.
    assemble_ms = sw.get_param(sw.sysids[0], "FORM_ASSEMBLE") * 1000
    now = sw.wait("LOCAL_POSITION_NED", timeout=5)
    since_ms = (now.time_boot_ms if now else 0) + assemble_ms
    done, seen = set(), set()
    errors = []
    end = time.time() + a.timeout
    while time.time() < end and len(done) < sw.n:
        # Samples of the distance to the slot; MISSION_ITEM_REACHED
        # messages that arrive meanwhile collect in sw.reached.
        errors.extend(sw.distances(0.5, since_ms).values())
        for s, seqs in sorted(sw.reached.items()):
            for seq in sorted(seqs - {x for v, x in seen if v == s}):
                print(f"vehicle {s} reached item {seq}", flush=True)
                seen.add((s, seq))
        done = {v for v, seqs in sw.reached.items() if last.get(v) in seqs}
    if errors:
        print(f"distance to slot: mean {sum(errors) / len(errors):.2f} m, worst {max(errors):.2f} m "
              f"({len(errors)} samples)")
    if a.max_error is not None and errors and max(errors) > a.max_error:
        print(f"a vehicle got {max(errors):.2f} m from its slot (more than {a.max_error} m)")
        return 1
    if len(done) == sw.n:
        print("every vehicle flew its mission")
        return 0
    print(f"timed out: finished {sorted(done)}")
    return 1


if __name__ == "__main__":
    sys.exit(main())
