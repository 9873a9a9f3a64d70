#!/usr/bin/env python3
"""Gateway-mode figures, side by side with the in-process swarm (not part
of CI; prints its figures):

- tracking error of the five-vehicle figure-eight flown by five
  `swarmgate agent` processes, and the same flown in-process (same shipped
  model, formation and start), measured from telemetry: each vehicle's
  LOCAL_POSITION_NED against the slot its agent reports
  (POSITION_TARGET_LOCAL_NED of the same time_boot_ms);
- CPU and memory of one agent process (from /proc over the window);
- setpoint latency: inside the agent (telemetry in to setpoint out, logged
  by `swarmgate agent` at exit) and the whole loop seen by the SITL
  (LOCAL_POSITION_NED out to the setpoint answering it in, over loopback
  UDP, logged by `swarmgate sitl` at exit).

    cargo build --release
    /tmp/swarmgate-test-venv/bin/python benches/gateway.py [--window 20] [--warmup 20]
"""

import argparse
import math
import os
import re
import signal
import socket
import subprocess
import sys
import tempfile
import time

from pymavlink import mavutil

M = mavutil.mavlink
N = 5
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def port():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    p = s.getsockname()[1]
    s.close()
    return p


def drain(g):
    while g.recv_match(blocking=False) is not None:
        pass


def launch(g):
    for cmd, p in [(M.MAV_CMD_DO_SET_MODE, [1, 4]), (M.MAV_CMD_COMPONENT_ARM_DISARM, [1]),
                   (M.MAV_CMD_NAV_TAKEOFF, [0, 0, 0, 0, 0, 0, 10])]:
        g.mav.command_long_send(0, 1, cmd, 0, *(p + [0] * (7 - len(p))))
        time.sleep(0.3)
    time.sleep(6)


def errors(g, comp, window):
    """Mean over the window of each vehicle's distance to its slot."""
    pos, tgt = {}, {}
    end = time.time() + window
    while time.time() < end:
        m = g.recv_match(type=["LOCAL_POSITION_NED", "POSITION_TARGET_LOCAL_NED"], blocking=True, timeout=0.3)
        if m is None:
            continue
        if m.get_type() == "LOCAL_POSITION_NED" and m.get_srcComponent() == 1:
            pos.setdefault(m.get_srcSystem(), {})[m.time_boot_ms] = m
        elif m.get_type() == "POSITION_TARGET_LOCAL_NED" and m.get_srcComponent() == comp:
            tgt.setdefault(m.get_srcSystem(), {})[m.time_boot_ms] = m
    d = []
    for s in pos:
        for t in set(pos[s]) & set(tgt.get(s, {})):
            d.append(math.hypot(pos[s][t].x - tgt[s][t].x, pos[s][t].y - tgt[s][t].y))
    return sum(d) / len(d), max(d), len(d)


def proc_cpu_rss(pid):
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    ticks = int(fields[11]) + int(fields[12])
    with open(f"/proc/{pid}/status") as f:
        rss = next(int(l.split()[1]) for l in f if l.startswith("VmRSS"))
    return ticks / os.sysconf("SC_CLK_TCK"), rss / 1024


def stop(p):
    p.send_signal(signal.SIGINT)
    try:
        p.wait(10)
    except subprocess.TimeoutExpired:
        p.kill()


def run(bin_, agents, a, tmp):
    vport, gport = port(), port()
    g = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gport}", source_system=255, source_component=190,
                                   dialect="common")
    # The gateway flies the greedy agents, so the in-process swarm does too.
    cmd = [bin_, "sitl", "--rollout-horizon", "0", "--endpoint", f"udpout:127.0.0.1:{gport}"]
    if agents:
        cmd += ["--external", "--endpoint", f"udpin:127.0.0.1:{vport}"]
    sitl_log = os.path.join(tmp, f"sitl-{agents}.log")
    sitl = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=open(sitl_log, "w"))
    procs = []
    if agents:
        procs = [subprocess.Popen([bin_, "agent", "--endpoint", f"udpout:127.0.0.1:{vport}", "--sysid", str(s)],
                                  stdout=subprocess.DEVNULL, stderr=open(os.path.join(tmp, f"agent{s}.log"), "w"))
                 for s in range(1, N + 1)]
    try:
        # pymavlink's udpin can send only after it has heard from us.
        if g.wait_heartbeat(timeout=10) is None:
            raise SystemExit("no heartbeat from swarmgate sitl")
        time.sleep(2)
        launch(g)
        if agents:
            g.mav.command_long_send(0, 191, M.MAV_CMD_MISSION_START, 0, 0, 0, 0, 0, 0, 0, 0)
        else:
            g.mav.command_long_send(0, 0, M.MAV_CMD_DO_SET_MODE, 0, 1, 23, 0, 0, 0, 0, 0)
        time.sleep(a.warmup)
        drain(g)
        c0 = proc_cpu_rss(procs[0].pid) if agents else None
        t0 = time.time()
        mean, mx, n = errors(g, 191 if agents else 1, a.window)
        res = {"mean": mean, "max": mx, "samples": n}
        if agents:
            c1 = proc_cpu_rss(procs[0].pid)
            res["cpu"] = 100 * (c1[0] - c0[0]) / (time.time() - t0)
            res["rss"] = c1[1]
    finally:
        for p in procs:
            stop(p)
        stop(sitl)
        g.close()
    if agents:
        lat = [re.search(r"p50_us=(\d+) p99_us=(\d+)", open(os.path.join(tmp, f"agent{s}.log")).read())
               for s in range(1, N + 1)]
        res["agent_p50"] = max(int(m.group(1)) for m in lat if m)
        res["agent_p99"] = max(int(m.group(2)) for m in lat if m)
        m = re.search(r"external setpoint loop.*p50_us=(\d+) p99_us=(\d+)", open(sitl_log).read())
        if m:
            res["loop_p50"], res["loop_p99"] = int(m.group(1)), int(m.group(2))
    return res


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bin", default=os.path.join(ROOT, "target", "release", "swarmgate"))
    ap.add_argument("--warmup", type=float, default=20.0, help="formation flight before the window, s")
    ap.add_argument("--window", type=float, default=20.0, help="measurement window, s")
    a = ap.parse_args()
    ap_tmp = tempfile.mkdtemp(prefix="swarmgate-gateway-bench-")
    print(f"logs in {ap_tmp}", flush=True)
    g = run(a.bin, True, a, ap_tmp)
    i = run(a.bin, False, a, ap_tmp)
    print(f"five-vehicle figure-eight, real time, {a.window:.0f} s window after {a.warmup:.0f} s of formation flight")
    print("| figure | five agent processes | in-process |")
    print("|---|---|---|")
    print(f"| mean distance to slot, m | {g['mean']:.3f} | {i['mean']:.3f} |")
    print(f"| max distance to slot, m | {g['max']:.2f} | {i['max']:.2f} |")
    print(f"| samples | {g['samples']} | {i['samples']} |")
    print(f"| one agent process: CPU, % of one core | {g['cpu']:.2f} | - |")
    print(f"| one agent process: RSS, MB | {g['rss']:.1f} | - |")
    print(f"| telemetry in to setpoint out inside the agent, p50 / p99 (worst agent), us | "
          f"{g['agent_p50']} / {g['agent_p99']} | - |")
    if "loop_p50" in g:
        print(f"| LOCAL_POSITION_NED out to its setpoint in, seen by the SITL (loopback UDP), p50 / p99, us | "
              f"{g['loop_p50']} / {g['loop_p99']} | - |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
