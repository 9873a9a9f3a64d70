"""MAVLink FTP with pymavlink 2.4.50's own `mavftp` client: every vehicle
serves `@PARAM/param.pck` (ArduPilot's packed parameter file, with and
without defaults) and its values equal what PARAM_REQUEST_LIST gives; the
download completes when the client drops 30% of what it receives."""

import random
import time

import pytest
from pymavlink import mavftp, mavutil

M = mavutil.mavlink


def ftp_client(sitl, sysid, loss_rx=0):
    settings = mavftp.MAVFTPSettings([
        ("debug", int, 0),
        ("pkt_loss_tx", int, 0),
        ("pkt_loss_rx", int, loss_rx),
        ("max_backlog", int, 5),
        ("burst_read_size", int, 80),
        ("write_size", int, 80),
        ("write_qsize", int, 5),
        # The download ends once nothing was sent for this long.
        ("idle_detection_time", float, 1.5),
        ("read_retry_time", float, 1.0),
        ("retry_time", float, 0.5),
    ])
    return mavftp.MAVFTP(sitl.gcs, target_system=sysid, target_component=1, settings=settings)


def ftp_params(sitl, sysid, with_defaults=True, loss_rx=0):
    """Downloads and decodes a vehicle's param.pck: (values, defaults) by name."""
    ftp = ftp_client(sitl, sysid, loss_rx)
    got = {}

    def done(fh):
        got["data"] = fh.read() if fh is not None else None

    path = "@PARAM/param.pck?withdefaults=1" if with_defaults else "@PARAM/param.pck"
    ftp.cmd_get([path], callback=done)
    ftp.process_ftp_reply("OpenFileRO", timeout=20)
    assert got.get("data"), f"no param.pck from vehicle {sysid}; sitl log:\n{sitl.output()[-2000:]}"
    pdata = mavftp.MAVFTP.ftp_param_decode(got["data"])
    assert pdata is not None, "param.pck does not decode"
    values = {n.decode(): v for (n, v, _t) in pdata.params}
    defaults = {n.decode(): v for (n, v, _t) in pdata.defaults} if pdata.defaults else None
    return values, defaults


def param_list(sitl, sysid):
    sitl.drain()
    sitl.gcs.mav.param_request_list_send(sysid, 1)
    got, count = {}, None
    end = time.time() + 5
    while time.time() < end and (count is None or len(got) < count):
        m = sitl.gcs.recv_match(type="PARAM_VALUE", blocking=True, timeout=1)
        if m and m.get_srcSystem() == sysid:
            got[m.param_id] = m.param_value
            count = m.param_count
    assert count and len(got) == count
    return got


def close(a, b):
    return abs(a - b) <= 1e-6 * max(1.0, abs(b))


def test_autopilot_version_advertises_mavftp(sitl):
    sitl.recv("HEARTBEAT")
    sitl.gcs.mav.command_long_send(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
    v = sitl.recv("AUTOPILOT_VERSION", cond=lambda m: m.get_srcSystem() == 1)
    assert v.capabilities & M.MAV_PROTOCOL_CAPABILITY_FTP


def test_param_pck_equals_the_parameter_protocol_on_every_vehicle(sitl):
    sitl.recv("HEARTBEAT")
    # A changed value shows in both, with its default beside it in param.pck.
    sitl.gcs.mav.param_set_send(2, 1, b"FORM_ORIG_N", 12.5, M.MAV_PARAM_TYPE_REAL32)
    sitl.recv("PARAM_VALUE", cond=lambda m: m.get_srcSystem() == 2 and m.param_id == "FORM_ORIG_N")
    for sysid in range(1, sitl.vehicles + 1):
        listed = param_list(sitl, sysid)
        values, defaults = ftp_params(sitl, sysid)
        assert sorted(values) == sorted(listed), (sysid, sorted(values))
        for name, v in listed.items():
            assert close(values[name], v), (sysid, name, values[name], v)
        assert values["SYSID_THISMAV"] == sysid
        assert defaults is not None and defaults["FORM_ORIG_N"] == 0.0
    values, defaults = ftp_params(sitl, 2, with_defaults=False)
    assert close(values["FORM_ORIG_N"], 12.5) and defaults is None


# mavftp draws its drops from Python's `random`. Seeded, each run drops the
# same replies, so the test cannot fail by chance: unseeded, about one run in
# 37 loses all three of the client's open attempts (0.3^3) and pymavlink
# gives up before the vehicle is involved at all.
@pytest.mark.parametrize("loss_seed", [1, 2, 3])
def test_param_pck_downloads_through_30_percent_loss(sitl, loss_seed):
    sitl.recv("HEARTBEAT")
    listed = param_list(sitl, 1)
    random.seed(loss_seed)
    values, _ = ftp_params(sitl, 1, loss_rx=30)
    assert sorted(values) == sorted(listed)
    for name, v in listed.items():
        assert close(values[name], v), (name, values[name], v)


def test_listing_and_refusals_carry_the_right_codes(sitl):
    sitl.recv("HEARTBEAT")
    ftp = ftp_client(sitl, 1)
    ftp.cmd_list(["/"])
    assert [e.name for e in ftp.list_result] == ["@PARAM"]
    ftp.cmd_list(["@PARAM"])
    assert [(e.name, e.is_dir) for e in ftp.list_result] == [("param.pck", False)]
    assert ftp.list_result[0].size_b > 6
    # The file system is read-only and has nothing else.
    assert ftp.cmd_rm(["@PARAM/param.pck"]).error_code == mavftp.FtpError.FileProtected
    assert ftp.cmd_mkdir(["logs"]).error_code == mavftp.FtpError.FileProtected
