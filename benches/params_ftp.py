"""How long a loopback ground station takes to know every parameter of every
vehicle, by the parameter protocol (PARAM_REQUEST_LIST, then
PARAM_REQUEST_READ for what was lost) and by MAVLink FTP
(@PARAM/param.pck, one open + burst read per vehicle, all vehicles at
once), side by side against one `swarmgate sitl` process; then pymavlink's
own `mavftp` client downloading one vehicle's param.pck ten times while it
drops 0%, 10% and 30% of what it receives.

    scripts/py-venv.sh   # prints the venv's python
    cargo build --release
    $PY benches/params_ftp.py --vehicles 250

Prints its figures; asserts nothing about time."""

import argparse
import os
import struct
import subprocess
import sys
import time

from pymavlink import mavftp, mavutil

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "tests", "py"))
from conftest import free_udp_port  # noqa: E402
BIN = os.environ.get("SWARMGATE_BIN", os.path.join(ROOT, "target", "release", "swarmgate"))
M = mavutil.mavlink


def wait_heartbeats(gcs, n, timeout=30):
    seen = set()
    end = time.time() + timeout
    while len(seen) < n and time.time() < end:
        m = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=1)
        if m:
            seen.add(m.get_srcSystem())
    return seen


def by_param_protocol(gcs, n, timeout=120):
    t0 = time.time()
    got = {s: {} for s in range(1, n + 1)}
    count = {}
    for s in range(1, n + 1):
        gcs.mav.param_request_list_send(s, 1)
    last_rx = time.time()
    while time.time() - t0 < timeout:
        m = gcs.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.2)
        if m is not None:
            s = m.get_srcSystem()
            if s in got:
                got[s][m.param_index] = m.param_value
                count[s] = m.param_count
            last_rx = time.time()
        done = [s for s in got if s in count and len(got[s]) == count[s]]
        if len(done) == n:
            return time.time() - t0, sum(len(v) for v in got.values())
        # What a GCS does after a quiet spell: ask for the missing ones.
        if time.time() - last_rx > 0.5:
            for s in got:
                if s not in count:
                    gcs.mav.param_request_list_send(s, 1)
                else:
                    for i in set(range(count[s])) - set(got[s]):
                        gcs.mav.param_request_read_send(s, 1, b"", i)
            last_rx = time.time()
    return None, sum(len(v) for v in got.values())


def ftp_payload(seq, session, opcode, size=0, offset=0, data=b""):
    p = struct.pack("<HBBBBBBI", seq, session, opcode, size, 0, 0, 0, offset) + data
    return list(p + bytes(251 - len(p)))


def by_ftp(gcs, n, timeout=120):
    """Opens @PARAM/param.pck on every vehicle, burst-reads each, re-reads
    gaps with ReadFile; the file's header says how many parameters."""
    path = b"@PARAM/param.pck"
    t0 = time.time()
    state = {s: {"size": None, "data": {}, "sent": 0.0} for s in range(1, n + 1)}

    def send(s, opcode, size=0, offset=0, data=b""):
        gcs.mav.file_transfer_protocol_send(0, s, 1, ftp_payload(0, 1, opcode, size, offset, data))
        state[s]["sent"] = time.time()

    for s in state:
        send(s, 4, len(path), 0, path)
    params = 0
    while time.time() - t0 < timeout:
        m = gcs.recv_match(type="FILE_TRANSFER_PROTOCOL", blocking=True, timeout=0.2)
        if m is not None:
            s = m.get_srcSystem()
            p = bytes(m.payload)
            _seq, _sess, opcode, size, req, _burst, _pad, offset = struct.unpack("<HBBBBBBI", p[:12])
            st = state.get(s)
            if st is not None and opcode == 128:
                if req == 4:
                    st["size"] = struct.unpack("<I", p[12:16])[0]
                    send(s, 15, 239, 0)
                elif req in (5, 15):
                    st["data"][offset] = p[12:12 + size]
        pending = 0
        for s, st in state.items():
            if st["size"] is None:
                pending += 1
                if time.time() - st["sent"] > 1.0:
                    send(s, 4, len(path), 0, path)
                continue
            have = sum(len(d) for d in st["data"].values())
            if have < st["size"]:
                pending += 1
                if time.time() - st["sent"] > 0.5:
                    # the first offset not yet held
                    off = 0
                    while off in st["data"]:
                        off += len(st["data"][off])
                    send(s, 5, 239, off)
        if pending == 0:
            for s, st in state.items():
                blob = b"".join(st["data"][o] for o in sorted(st["data"]))
                params += struct.unpack("<HHH", blob[:6])[2]
                send(s, 1)
            return time.time() - t0, params
    return None, params


def pymavlink_ftp(gcs, loss):
    settings = mavftp.MAVFTPSettings([
        ("debug", int, 0), ("pkt_loss_tx", int, 0), ("pkt_loss_rx", int, loss),
        ("max_backlog", int, 5), ("burst_read_size", int, 80), ("write_size", int, 80),
        ("write_qsize", int, 5), ("idle_detection_time", float, 1.2),
        ("read_retry_time", float, 1.0), ("retry_time", float, 0.5),
    ])
    ftp = mavftp.MAVFTP(gcs, target_system=1, target_component=1, settings=settings)
    got = {}
    t0 = time.time()
    ftp.cmd_get(["@PARAM/param.pck?withdefaults=1"], callback=lambda fh: got.setdefault("t", time.time()))
    ftp.process_ftp_reply("OpenFileRO", timeout=30)
    return got["t"] - t0 if "t" in got else None


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--vehicles", type=int, default=250)
    a = ap.parse_args()
    port = free_udp_port()
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190)
    proc = subprocess.Popen([BIN, "sitl", "--vehicles", str(a.vehicles), "--endpoint",
                             f"udpout:127.0.0.1:{port}"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        seen = wait_heartbeats(gcs, a.vehicles)
        print(f"{len(seen)} vehicles heard")
        t, k = by_param_protocol(gcs, a.vehicles)
        print(f"parameter protocol: {k} parameters of {a.vehicles} vehicles in "
              + (f"{t:.2f} s" if t else "(incomplete)"))
        t2, k2 = by_ftp(gcs, a.vehicles)
        print(f"MAVLink FTP @PARAM/param.pck: {k2} parameters of {a.vehicles} vehicles in "
              + (f"{t2:.2f} s" if t2 else "(incomplete)"))
        if t and t2:
            print(f"ratio (parameter protocol / FTP): {t / t2:.1f}x")
        for loss in (0, 10, 30):
            runs = [pymavlink_ftp(gcs, loss) for _ in range(10)]
            ok = [t for t in runs if t is not None]
            print(f"pymavlink mavftp, one vehicle's param.pck, {loss}% of replies dropped: "
                  f"{len(ok)}/10 complete, mean {sum(ok) / max(1, len(ok)):.2f} s, "
                  f"max {max(ok, default=0):.2f} s")
    finally:
        proc.terminate()
        proc.wait(10)


if __name__ == "__main__":
    sys.exit(main())
