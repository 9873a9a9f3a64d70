"""Shared helpers of the example scripts: a pymavlink link to a swarm of
vehicles (ArduPilot-flavour mode numbers, the swarmgate default).

`component` is who gets the formation parameters, missions and the start:
1, the vehicles themselves (`swarmgate sitl`), or 191, the onboard-computer
component of `swarmgate agent` (gateway mode), which leaves the autopilots'
own missions alone."""

import math
import time

from pymavlink import mavutil

M = mavutil.mavlink
GUIDED, AUTO, FORMATION = 4, 3, 23  # ArduPilot copter custom modes (FOLLOW = formation)


class Swarm:
    def __init__(self, url, vehicles, timeout=30, component=1):
        self.link = mavutil.mavlink_connection(url, source_system=255, source_component=190, dialect="common")
        self.n = vehicles
        self.comp = component
        self.reached = {}  # sysid -> MISSION_ITEM_REACHED seqs seen
        heard, agents = set(), set()
        end = time.time() + timeout
        while len(heard) < vehicles or (component != 1 and len(agents & heard) < vehicles):
            if time.time() > end:
                raise SystemExit(f"within {timeout} s heard vehicles {sorted(heard)}"
                                 + (f", agents {sorted(agents)}" if component != 1 else ""))
            m = self.link.recv_match(type="HEARTBEAT", blocking=True, timeout=1)
            if m is None or m.type == M.MAV_TYPE_GCS:
                continue
            if m.get_srcComponent() == 1:
                heard.add(m.get_srcSystem())
            elif m.get_srcComponent() == component:
                agents.add(m.get_srcSystem())
        self.sysids = sorted(heard)[:vehicles]
        print(f"vehicles: {self.sysids}" + (f", each with its agent (component {component})" if component != 1 else ""),
              flush=True)

    def send(self, msg):
        self.link.mav.send(msg)

    def recv(self, timeout):
        """The next message of any type. Every receive goes through here so
        that MISSION_ITEM_REACHED reports, which come once per waypoint and
        often from every vehicle in the same instant, are never lost while
        the script waits for something else: they collect in `reached`."""
        m = self.link.recv_match(blocking=True, timeout=timeout)
        if m is not None and m.get_type() == "MISSION_ITEM_REACHED":
            self.reached.setdefault(m.get_srcSystem(), set()).add(m.seq)
        return m

    def wait(self, types, cond=lambda m: True, timeout=5):
        types = [types] if isinstance(types, str) else types
        end = time.time() + timeout
        while time.time() < end:
            m = self.recv(min(0.5, max(0.01, end - time.time())))
            if m is not None and m.get_type() in types and cond(m):
                return m
        return None

    def command_all(self, cmd, *p, timeout=5):
        """One COMMAND_LONG to system 0 (every vehicle); each one's ack."""
        p = list(p) + [0.0] * (7 - len(p))
        self.link.mav.command_long_send(0, 0, cmd, 0, *p)
        results = {}
        end = time.time() + timeout
        while len(results) < self.n and time.time() < end:
            a = self.wait("COMMAND_ACK", lambda m: m.command == cmd, timeout=end - time.time())
            if a:
                results[a.get_srcSystem()] = a.result
        bad = {s: r for s, r in results.items() if r != M.MAV_RESULT_ACCEPTED}
        if len(results) < self.n or bad:
            raise SystemExit(f"command {cmd}: acks {results}")

    def start_all(self, timeout=5):
        """MAV_CMD_MISSION_START to system 0 of our component: every vehicle
        (or every agent) starts at the same instant."""
        if self.comp == 1:
            return self.command_all(M.MAV_CMD_MISSION_START, 0, 0, timeout=timeout)
        self.link.mav.command_long_send(0, self.comp, M.MAV_CMD_MISSION_START, 0, 0, 0, 0, 0, 0, 0, 0)
        results = {}
        end = time.time() + timeout
        while len(results) < self.n and time.time() < end:
            a = self.wait("COMMAND_ACK", lambda m: m.command == M.MAV_CMD_MISSION_START
                          and m.get_srcComponent() == self.comp, timeout=end - time.time())
            if a:
                results[a.get_srcSystem()] = a.result
        if len(results) < self.n or any(r != M.MAV_RESULT_ACCEPTED for r in results.values()):
            raise SystemExit(f"MISSION_START to component {self.comp}: acks {results}")

    def get_param(self, sysid, name):
        for _ in range(3):
            self.link.mav.param_request_read_send(sysid, self.comp, name.encode(), -1)
            v = self.wait("PARAM_VALUE", lambda m: m.get_srcSystem() == sysid and m.get_srcComponent() == self.comp
                          and m.param_id == name, 2)
            if v is not None:
                return v.param_value
        raise SystemExit(f"no PARAM_VALUE for {name} from {sysid}")

    def set_param(self, sysid, name, value, kind=M.MAV_PARAM_TYPE_REAL32):
        for _ in range(3):
            self.link.mav.param_set_send(sysid, self.comp, name.encode(), float(value), kind)
            v = self.wait("PARAM_VALUE", lambda m: m.get_srcSystem() == sysid and m.get_srcComponent() == self.comp
                          and m.param_id == name, 2)
            if v is not None:
                return v.param_value
        raise SystemExit(f"no PARAM_VALUE for {name} from {sysid}")

    def upload(self, sysid, items):
        """Mission upload by the mission protocol; returns the MISSION_ACK type."""
        self.link.mav.mission_count_send(sysid, self.comp, len(items), M.MAV_MISSION_TYPE_MISSION)
        while True:
            m = self.wait(["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"],
                          lambda m: m.get_srcSystem() == sysid and m.get_srcComponent() == self.comp, 5)
            if m is None:
                raise SystemExit(f"vehicle {sysid}: mission upload stalled")
            if m.get_type() == "MISSION_ACK":
                return m.type
            self.send(items[m.seq])

    def launch(self, alt=10.0):
        self.command_all(M.MAV_CMD_DO_SET_MODE, 1, GUIDED)
        self.command_all(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        self.command_all(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt)
        up = set()
        while len(up) < self.n:
            m = self.wait("GLOBAL_POSITION_INT", lambda m: m.relative_alt > alt * 900, 30)
            if m is None:
                raise SystemExit(f"take-off: only {sorted(up)} reached {alt} m")
            up.add(m.get_srcSystem())
        print(f"all {self.n} vehicles at {alt:.0f} m")

    def distances(self, window=1.0, since_ms=0):
        """Each vehicle's distance to its slot, from LOCAL_POSITION_NED and
        POSITION_TARGET_LOCAL_NED (the slot the agent tracks) of the same
        instant (matched by time_boot_ms, from `since_ms` on)."""
        pos, tgt = {}, {}
        end = time.time() + window
        while time.time() < end:
            m = self.wait(["LOCAL_POSITION_NED", "POSITION_TARGET_LOCAL_NED"], timeout=end - time.time())
            if m is None:
                break
            if m.time_boot_ms < since_ms:
                continue
            if m.get_type() == "LOCAL_POSITION_NED":
                if m.get_srcComponent() != 1:
                    continue
                d = pos
            else:
                # The slot: from whoever flies the vehicle (in-process agent
                # or gateway agent).
                if m.get_srcComponent() != self.comp:
                    continue
                d = tgt
            d.setdefault(m.get_srcSystem(), {})[m.time_boot_ms] = m
        out = {}
        for s in self.sysids:
            common = set(pos.get(s, {})) & set(tgt.get(s, {}))
            if common:
                t = max(common)
                p, q = pos[s][t], tgt[s][t]
                out[s] = math.hypot(p.x - q.x, p.y - q.y)
        return out


def waypoint(sysid, seq, lat, lon, alt=10.0, comp=1):
    return M.MAVLink_mission_item_int_message(
        sysid, comp, seq, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_WAYPOINT, 0, 1,
        0, 0, 0, math.nan, int(round(lat * 1e7)), int(round(lon * 1e7)), alt)


def offset(home, north, east):
    """lat, lon of a point north/east of home, m (flat earth)."""
    lat0, lon0 = home
    return lat0 + north / 111_319.5, lon0 + east / (111_319.5 * math.cos(math.radians(lat0)))
