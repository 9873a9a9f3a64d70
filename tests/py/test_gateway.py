"""Gateway mode: a SITL swarm in external control plus one `swarmgate
agent` process per vehicle. The formation converges (distance of each
vehicle, from its LOCAL_POSITION_NED, to the slot its agent reports as
POSITION_TARGET_LOCAL_NED from component 191); killing one agent puts its
vehicle into the setpoint-loss failsafe while the others keep flying;
restarted with its state file it rejoins in phase."""

import math
import re
import signal
import subprocess
import time

from pymavlink import mavutil

from conftest import BIN, free_udp_port

M = mavutil.mavlink
N = 5


def drain(gcs):
    """Drops what piled up while the test slept: a full receive buffer
    would drop the replies we wait for."""
    while gcs.recv_match(blocking=False) is not None:
        pass


def distances(gcs, window=1.5):
    pos, tgt = {}, {}
    end = time.time() + window
    while time.time() < end:
        m = gcs.recv_match(type=["LOCAL_POSITION_NED", "POSITION_TARGET_LOCAL_NED"], blocking=True, timeout=0.3)
        if m is None:
            continue
        if m.get_type() == "LOCAL_POSITION_NED" and m.get_srcComponent() == 1:
            pos.setdefault(m.get_srcSystem(), {})[m.time_boot_ms] = m
        elif m.get_type() == "POSITION_TARGET_LOCAL_NED" and m.get_srcComponent() == 191:
            tgt.setdefault(m.get_srcSystem(), {})[m.time_boot_ms] = m
    out = {}
    for s in pos:
        common = set(pos[s]) & set(tgt.get(s, {}))
        if common:
            t = max(common)
            out[s] = math.hypot(pos[s][t].x - tgt[s][t].x, pos[s][t].y - tgt[s][t].y)
    return out, pos


def test_agents_in_their_own_processes_fly_the_formation(tmp_path):
    vport, gport = free_udp_port(), free_udp_port()
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gport}", source_system=255, source_component=190, dialect="common")
    sitl = subprocess.Popen([BIN, "sitl", "--external", "--speedup", "2",
                             "--endpoint", f"udpin:127.0.0.1:{vport}", "--endpoint", f"udpout:127.0.0.1:{gport}"],
                            stdout=subprocess.DEVNULL, stderr=open(tmp_path / "sitl.log", "w"))
    state = tmp_path / "state"

    def agent(s, log="w"):
        return subprocess.Popen([BIN, "agent", "--endpoint", f"udpout:127.0.0.1:{vport}", "--sysid", str(s),
                                 "--state", str(state)],
                                stdout=subprocess.DEVNULL, stderr=open(tmp_path / f"agent{s}.log", log))
    agents = {s: agent(s) for s in range(1, N + 1)}
    try:
        seen = set()
        end = time.time() + 10
        while len(seen) < N and time.time() < end:
            m = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=1)
            if m and m.get_srcComponent() == 191:
                seen.add(m.get_srcSystem())
        assert sorted(seen) == list(range(1, N + 1)), f"agent heartbeats: {seen}"
        for cmd, p in [(M.MAV_CMD_DO_SET_MODE, [1, 4]), (M.MAV_CMD_COMPONENT_ARM_DISARM, [1]),
                       (M.MAV_CMD_NAV_TAKEOFF, [0, 0, 0, 0, 0, 0, 10])]:
            gcs.mav.command_long_send(0, 1, cmd, 0, *(p + [0] * (7 - len(p))))
            time.sleep(0.3)
        time.sleep(4)
        drain(gcs)
        # One start for every agent (component 191 of every system).
        gcs.mav.command_long_send(0, 191, M.MAV_CMD_MISSION_START, 0, 0, 0, 0, 0, 0, 0, 0)
        acks = set()
        end = time.time() + 3
        while len(acks) < N and time.time() < end:
            a = gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.5)
            if a and a.get_srcComponent() == 191 and a.command == M.MAV_CMD_MISSION_START:
                assert a.result == M.MAV_RESULT_ACCEPTED
                acks.add(a.get_srcSystem())
        assert len(acks) == N, acks
        time.sleep(12)  # 24 s of simulation
        drain(gcs)
        means = []
        for _ in range(4):
            d, _ = distances(gcs)
            assert len(d) == N, d
            means.append(sum(d.values()) / N)
        assert max(means) < 1.0, means
        # Kill agent 3: vehicle 3 trips the failsafe (GUID_TIMEOUT 3 s) and stops.
        drain(gcs)
        agents[3].kill()
        agents[3].wait()
        t_kill = time.time()
        st = None
        while time.time() < t_kill + 8 and st is None:
            m = gcs.recv_match(type="STATUSTEXT", blocking=True, timeout=0.5)
            if m and m.get_srcSystem() == 3 and "Setpoint timeout" in m.text:
                st = time.time() - t_kill
        # GUID_TIMEOUT is 3 s of vehicle time: 1.5 s of wall time at 2x.
        assert st is not None and st < 4.0, st
        # Held: after 8 s of braking and return it is (nearly) still.
        time.sleep(4)
        drain(gcs)
        d, pos = distances(gcs)
        v3 = pos[3][max(pos[3])]
        assert math.hypot(v3.vx, v3.vy) < 1.0, (v3.vx, v3.vy)
        others = [d[s] for s in (1, 2, 4, 5)]
        assert sum(others) / 4 < 1.0, d
        # The broadcast start reached every agent at nearly one instant:
        # their formation epochs (Unix time, from SYSTEM_TIME) agree.
        epochs = []
        for a in range(1, N + 1):
            log = (tmp_path / f"agent{a}.log").read_text()
            m = re.search(r"epoch_us=(\d+)", log)
            assert m, log
            epochs.append(int(m.group(1)))
        spread_ms = (max(epochs) - min(epochs)) / 1000
        print(f"formation epochs of {N} agents within {spread_ms:.1f} ms")
        assert spread_ms < 50, epochs
        # Restarted with its state file, agent 3 rejoins in phase: vehicle
        # 3 back in GUIDED and on its slot.
        agents[3] = agent(3, log="a")
        rejoined = None
        t0 = time.time()
        while time.time() < t0 + 20 and rejoined is None:
            time.sleep(1)
            drain(gcs)
            d, _ = distances(gcs, window=1.0)
            if 3 in d and d[3] < 1.0:
                rejoined = time.time() - t0
        log3 = (tmp_path / "agent3.log").read_text()
        assert rejoined is not None, log3
        assert "rejoined the saved formation in phase" in log3, log3
        print(f"agent 3 restarted: back on its slot after {rejoined:.1f} s")
        assert re.findall(r"epoch_us=(\d+)", log3)[-1] == str(epochs[2])
    finally:
        for a in agents.values():
            if a.poll() is None:
                a.send_signal(signal.SIGINT)
        for a in agents.values():
            try:
                a.wait(5)
            except subprocess.TimeoutExpired:
                a.kill()
        sitl.send_signal(signal.SIGINT)
        sitl.wait(10)
        gcs.close()
    assert sitl.returncode == 0
