#!/usr/bin/env python3
"""Formation mission, way (a): pick a library formation and start it.

Sets FORM_ID on every vehicle (the index in `swarmgate formations list
--set all`; -1 keeps the configured formation), takes off, then one
DO_SET_MODE to system 0 switches every vehicle into the formation mode
(ArduPilot FOLLOW, 23) at the same instant. Prints the distances to the
slots until the formation is reached (mean under --reached m for 5 s).

    swarmgate sitl &                       # 5 vehicles, udpout:127.0.0.1:14550
    python3 examples/formation_library.py  # exits 0 when the formation is reached
"""

import argparse
import sys
import time

from swarm_link import FORMATION, M, Swarm


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--connect", default="udpin:0.0.0.0:14550")
    ap.add_argument("--vehicles", type=int, default=5)
    ap.add_argument("--formation-id", type=int, default=-1)
    ap.add_argument("--reached", type=float, default=1.0, help="mean distance to slot counted as reached, m")
    ap.add_argument("--timeout", type=float, default=180.0)
    a = ap.parse_args()
    sw = Swarm(a.connect, a.vehicles)
    for s in sw.sysids:
        sw.set_param(s, "FORM_ID", a.formation_id, M.MAV_PARAM_TYPE_INT32)
    sw.launch()
    sw.command_all(M.MAV_CMD_DO_SET_MODE, 1, FORMATION)
    print("formation mode on every vehicle")
    end = time.time() + a.timeout
    good_since = None
    while time.time() < end:
        d = sw.distances()
        mean = sum(d.values()) / max(len(d), 1)
        print("distance to slot: " + " ".join(f"{s}:{v:.2f}" for s, v in sorted(d.items())) + f"  mean {mean:.2f} m", flush=True)
        if len(d) == sw.n and mean < a.reached:
            good_since = good_since or time.time()
            if time.time() - good_since >= 5:
                print("formation reached")
                return 0
        else:
            good_since = None
    print("timed out before the formation was reached")
    return 1


if __name__ == "__main__":
    sys.exit(main())
