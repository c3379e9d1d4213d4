"""flight.ulg: the companion's flight as a ULog (companion/ulog.py), read back by programs nobody here wrote.

Contract: pyulog (the reader of Flight Review) opens every flight.ulg, its topics match
history.csv to the last sample (bit for bit: the fields are doubles), the flight's parameters are ULog
parameters and STATUSTEXT / events are logged strings in the vehicle's clock. PX4's format rules (ULog
File Format spec) are checked on the bytes: header, flag bits first, definitions (F/I/P) before the
first subscription, then only A/D/L messages in time order, every format starting with
``uint64_t timestamp``. pyulog's command-line tools ulog_info, ulog_messages and ulog_params open it.
"""
from __future__ import annotations

import asyncio
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pyulog import ULog

from companion import history_schema as hs
from companion.analysis.logs import read_flight_ulog
from companion.flightlog import RowLog, read_history_csv
from companion.ulog import topic_layout, write_flight_ulog


def _tool(name: str) -> str:
    path = Path(sys.executable).parent / name
    assert path.exists(), f"pyulog tool {name} not installed next to {sys.executable}"
    return str(path)


def _synthetic_history(path: Path, rows: int = 300) -> dict[str, np.ndarray]:
    """A flight history with every FLIGHT_COLUMNS column: seeded random values, NaNs, vehicle time at 250 Hz
    truncated to ms as PX4's time_boot_ms (repeats included)."""
    rng = np.random.default_rng(30)
    log = RowLog(hs.FLIGHT_COLUMNS, path)
    vt = 12.345 + np.floor(np.arange(rows) * 10.0) * 1e-3     # 100 Hz rows in ms
    vt[5] = vt[4]                                            # a repeated vehicle stamp
    vt[9] = np.nan                                           # a row without one: stamped as the row before
    for i in range(rows):
        row = rng.normal(size=len(hs.FLIGHT_COLUMNS)) * 10.0 ** rng.integers(-6, 4, size=len(hs.FLIGHT_COLUMNS))
        row[0], row[1] = i * 0.01, vt[i]
        if i % 7 == 0:
            row[hs.FLIGHT_COLUMNS.index("payload_x_m")] = np.nan
        log.append(row)
    log.close()
    return read_history_csv(path)


def _messages(raw: bytes):
    """(type, payload) of every message after the 16-byte header."""
    i, out = 16, []
    while i < len(raw):
        size, kind = struct.unpack_from("<HB", raw, i)
        out.append((chr(kind), raw[i + 3:i + 3 + size]))
        i += 3 + size
    assert i == len(raw)
    return out


def test_flight_ulog_round_trip_and_format_rules(tmp_path):
    hist = _synthetic_history(tmp_path / "history.csv")
    msgs = [(12.5, 4, "[vehicle] Preflight Fail: low battery"), (float("nan"), 6, "[slungload] connect"),
            (99.0, 6, "[slungload] after the last row")]
    params = {"quad_mass_kg": 1.52, "rpm_max": 9500, "cables_0_unstretched_length_m": 1.0}
    out = write_flight_ulog(tmp_path / "flight.ulg", tmp_path / "history.csv", parameters=params,
                            info={"sys_name": "slungload", "boot_time_utc_us": 1798121007118424},
                            messages=msgs)
    # pyulog: every column back bit for bit, in row order, stamped with vehicle_t_s
    back = read_flight_ulog(out)
    assert set(back) == set(hist)
    for c in hist:
        assert np.array_equal(back[c], hist[c], equal_nan=True), c
    u = ULog(str(out))
    expect = np.round(hist["vehicle_t_s"] * 1e6)
    expect[9] = expect[8]
    for d in u.data_list:
        assert np.array_equal(d.data["timestamp"], expect.astype(np.uint64))
    assert u.msg_info_dict["sys_name"] == "slungload"
    assert u.msg_info_dict["boot_time_utc_us"] == 1798121007118424
    assert u.initial_parameters["rpm_max"] == 9500
    assert u.initial_parameters["quad_mass_kg"] == pytest.approx(1.52, rel=1e-7)    # ULog params are float32
    logged = [(m.timestamp, m.log_level_str(), m.message) for m in u.logged_messages]
    t0 = int(round(hist["vehicle_t_s"][0] * 1e6))
    assert logged == [(t0, "INFO", "[slungload] connect"), (12_500_000, "WARNING", msgs[0][2]),
                      (99_000_000, "INFO", msgs[2][2])]
    assert u.start_timestamp == t0
    # PX4's format rules, on the bytes
    raw = out.read_bytes()
    assert raw[:7] == b"ULog\x01\x12\x35" and raw[7] == 1 and struct.unpack_from("<Q", raw, 8)[0] == t0
    kinds = _messages(raw)
    assert kinds[0][0] == "B" and len(kinds[0][1]) == 40 and kinds[0][1][8] & 1 == 0    # no appended data
    first_a = next(i for i, (k, _) in enumerate(kinds) if k == "A")
    assert {k for k, _ in kinds[1:first_a]} == {"F", "I", "P"}
    assert {k for k, _ in kinds[first_a:]} <= {"A", "D", "L"}
    for k, p in kinds:
        if k == "F":
            assert p.split(b":", 1)[1].startswith(b"uint64_t timestamp;")
            assert {f.split(b" ")[0] for f in p.split(b":", 1)[1].split(b";") if f} == {b"uint64_t", b"double"}
        if k in "IP":     # PlotJuggler's parser: parameters int32_t/float only; information char[n] or numbers
            key_type = p[1:1 + p[0]].split(b" ")[0]
            assert key_type in ((b"int32_t", b"float") if k == "P" else (b"int32_t", b"uint64_t")) \
                or (k == "I" and key_type.startswith(b"char[")), (k, p)
    stamps = [struct.unpack_from("<Q", p, 2 if k == "D" else 1)[0] for k, p in kinds if k in "DL"]
    assert stamps == sorted(stamps)
    # pyulog's PX4 helper, which Flight Review runs on every log it shows
    from pyulog.px4 import PX4ULog
    px4 = PX4ULog(u)
    assert px4.get_mav_type() and px4.get_estimator()
    px4.add_roll_pitch_yaw()
    # pyulog's own command-line tools open it
    info = subprocess.run([_tool("ulog_info"), str(out)], capture_output=True, text=True, timeout=60)
    assert info.returncode == 0 and "slungload_quad" in info.stdout, info.stderr
    assert f"{len(hist['t_s'])}" in info.stdout
    lm = subprocess.run([_tool("ulog_messages"), str(out)], capture_output=True, text=True, timeout=60)
    assert lm.returncode == 0 and "Preflight Fail: low battery" in lm.stdout, lm.stderr
    lp = subprocess.run([_tool("ulog_params"), str(out)], capture_output=True, text=True, timeout=60)
    assert lp.returncode == 0 and "rpm_max,9500" in lp.stdout, lp.stderr


def test_every_topic_fits_one_ulog_message_and_every_column_has_a_home():
    for cols in (hs.FLIGHT_COLUMNS, hs.sim_columns(2)):
        layout = topic_layout(cols)
        assert sorted(c for _, cs in layout for c in cs) == sorted(cols)
        for _, cs in layout:
            assert 2 + 8 + 8 * len(cs) < 0xFFFF


def test_a_history_cut_short_by_a_kill_ends_the_ulog_at_the_last_whole_row(tmp_path):
    hist = _synthetic_history(tmp_path / "history.csv", rows=50)
    with open(tmp_path / "history.csv", "a") as fh:
        fh.write("0.5,12.9,1.0")                                     # a last line without its newline
    back = read_flight_ulog(write_flight_ulog(tmp_path / "flight.ulg", tmp_path / "history.csv"))
    assert len(back["t_s"]) == 50 and np.array_equal(back["quad_x_m"], hist["quad_x_m"])


def test_hitl_flight_writes_flight_ulg_matching_its_history(tmp_path):
    """A lockstep hitl flight (emulated PX4): flight.ulg beside history.csv, the same rows to the last sample,
    the vehicle's parameters and the companion's events as logged strings (this flight's vehicle sends no
    STATUSTEXT; test_statustext_from_the_tlog_in_vehicle_time covers those)."""
    from sim_bridge.hitl.command import load_target, run_hitl
    sc, _ = load_target("sim2")
    result, _ = asyncio.run(run_hitl(sc.replace(duration_s=2.0), status=False, plots=False, out_dir=tmp_path))
    hist = read_history_csv(tmp_path / "history.csv")
    back = read_flight_ulog(tmp_path / "flight.ulg")
    assert set(back) == set(hist) and len(hist["t_s"]) > 50
    for c in hist:
        assert np.array_equal(back[c], hist[c], equal_nan=True), c
    u = ULog(str(tmp_path / "flight.ulg"))
    assert u.initial_parameters["swing_period_s"] > 0 and "cables_0_unstretched_length_m" in u.initial_parameters
    texts = [m.message for m in u.logged_messages]
    assert any(t.startswith("[slungload] OFFBOARD") for t in texts), texts
    # the events are in the vehicle's clock: OFFBOARD comes before the first row (schedule t = 0)
    t_off = next(m.timestamp for m in u.logged_messages if m.message.startswith("[slungload] OFFBOARD"))
    assert t_off <= round(hist["vehicle_t_s"][0] * 1e6)
    assert "boot_time_utc_us" in u.msg_info_dict


def test_statustext_from_the_tlog_in_vehicle_time(tmp_path):
    """STATUSTEXT frames in a tlog (pymavlink-encoded, as PX4 sends them) come out at the vehicle time of the
    state message before them, with their severity; chunked texts (id != 0) are joined; the companion's own
    frames are left out; the boot UTC is the first state frame's stamp minus its boot time."""
    from pymavlink.dialects.v20 import common as mavlink2
    from companion.analysis.tlog_events import vehicle_messages
    px4, own = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1), mavlink2.MAVLink(None, srcSystem=255,
                                                                                     srcComponent=190)
    utc0 = 1_798_121_000.0
    recs = []

    def rec(t_utc, link, msg):
        recs.append(struct.pack(">Q", int(t_utc * 1e6)) + msg.pack(link))

    rec(utc0, px4, mavlink2.MAVLink_statustext_message(6, b"before any state", 0, 0))
    rec(utc0 + 0.1, px4, mavlink2.MAVLink_attitude_message(20_000, 0, 0, 0, 0, 0, 0))
    rec(utc0 + 0.2, own, mavlink2.MAVLink_statustext_message(6, b"the companion's own", 0, 0))
    rec(utc0 + 0.3, px4, mavlink2.MAVLink_odometry_message(20_250_000, 1, 8, 0, 0, 0, [1, 0, 0, 0], 0, 0, 0,
                                                           0, 0, 0, [float("nan")] * 21, [float("nan")] * 21))
    rec(utc0 + 0.4, px4, mavlink2.MAVLink_statustext_message(4, b"Failsafe enabled: no offboard", 0, 0))
    long = "x" * 50
    rec(utc0 + 0.5, px4, mavlink2.MAVLink_statustext_message(3, long.encode(), 7, 0))
    rec(utc0 + 0.6, px4, mavlink2.MAVLink_statustext_message(3, b"tail", 7, 1))
    (tmp_path / "flight.tlog").write_bytes(b"".join(recs))
    texts, boot = vehicle_messages(tmp_path / "flight.tlog", own_system=255)
    assert texts[0][1:] == (6, "before any state") and texts[0][0] != texts[0][0]     # NaN: no state yet
    assert texts[1:] == [(20.25, 4, "Failsafe enabled: no offboard"), (20.25, 3, long + "tail")]
    assert boot == int(round((utc0 + 0.1 - 20.0) * 1e6))
    assert vehicle_messages(tmp_path / "missing.tlog", 255) == ([], None)
