"""Log download (MAVLink's log protocol) with MAVSDK-Python's ``log_files`` plugin, the client QGroundControl-like
tools use: against ``serve`` (sim_bridge/vehicle/log_service.py: its tlog and ``--log-dir``) and against real PX4
v1.17 SITL (its ULogs). Judged by the bytes: what MAVSDK writes equals the file the vehicle listed, pyulog
opens PX4's, pymavlink reads serve's tlog.
"""
from __future__ import annotations

import asyncio
import random

import pytest
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.log_files import LogFilesAsync

from sim_bridge.vehicle.log_service import CHUNK_BYTES
from sim_bridge.vehicle.vehicle import SimVehicle, VehicleConfig


async def _download_all(url: str, folder, timeout_s: float = 60.0):
    """MAVSDK: the entries, and each downloaded into ``folder``; returns [(entry, bytes)]."""
    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(config) as mv:
        await mv.add_any_connection(url)
        drone = await mv.first_autopilot(timeout_s=20.0)
        assert drone is not None, "MAVSDK found no autopilot on " + url
        logs = LogFilesAsync(drone)
        entries = await asyncio.wait_for(logs.get_entries(), timeout_s)
        out = []
        for e in entries:
            path = folder / f"log_{e.id}.bin"
            async def run(e=e, path=path):
                async for _ in logs.download_log_file(e, str(path)):
                    pass
            await asyncio.wait_for(run(), timeout_s)
            out.append((e, path.read_bytes()))
        return out


def test_serve_offers_its_tlog_and_log_dir_to_mavsdk_log_files(tmp_path):
    """Two logs listed (the tlog, a ULog-named file of ``--log-dir``) with their sizes; each downloaded by
    MAVSDK equals the file's bytes as listed; the tlog downloaded is readable by pymavlink."""
    log_dir = tmp_path / "logs"
    log_dir.mkdir()
    rng = random.Random(7)
    blob = bytes(rng.randrange(256) for _ in range(CHUNK_BYTES * 37 + 11))     # not a chunk multiple
    (log_dir / "2026-12-24_flight.ulg").write_bytes(blob)
    tlog = tmp_path / "serve.tlog"

    async def main():
        v = SimVehicle(config=VehicleConfig(links=("udpin://127.0.0.1:0",), tlog_path=str(tlog),
                                            log_dir=str(log_dir)))
        await v.start()
        try:
            await asyncio.sleep(1.0)                          # some telemetry in the tlog
            port = v.links[0].local_address[1]
            return await _download_all(f"udpout://127.0.0.1:{port}", tmp_path), v.log_service.counters
        finally:
            await v.stop()

    got, counters = asyncio.run(main())
    assert len(got) == 2 and counters["log_lists"] >= 1
    (tlog_entry, tlog_bytes), (ulg_entry, ulg_bytes) = got
    assert ulg_entry.size_bytes == len(blob) and ulg_bytes == blob
    assert tlog_entry.size_bytes == len(tlog_bytes) > 1000
    assert tlog.read_bytes()[:len(tlog_bytes)] == tlog_bytes        # the tlog as it was when listed
    from pymavlink import mavutil
    copy = tmp_path / "copy.tlog"
    copy.write_bytes(tlog_bytes)
    m = mavutil.mavlink_connection(str(copy))
    types = set()
    while (msg := m.recv_match(blocking=False)) is not None:
        types.add(msg.get_type())
    assert "HEARTBEAT" in types and "ATTITUDE" in types


def test_serve_without_logs_answers_an_empty_list(tmp_path):
    """No logs: one LOG_ENTRY with num_logs 0 (as PX4), so MAVSDK says NO_LOGFILES at once instead of timing out."""
    from mavsdk.plugins.log_files.log_files import LogFilesError, LogFilesResult

    async def main():
        v = SimVehicle(config=VehicleConfig(links=("udpin://127.0.0.1:0",)))
        await v.start()
        try:
            await asyncio.sleep(0.3)
            t0 = asyncio.get_running_loop().time()
            with pytest.raises(LogFilesError) as err:
                await _download_all(f"udpout://127.0.0.1:{v.links[0].local_address[1]}", tmp_path, 20.0)
            return err.value, asyncio.get_running_loop().time() - t0
        finally:
            await v.stop()
    error, took_s = asyncio.run(main())
    assert error.result == LogFilesResult.NO_LOGFILES and error.origin == "get_entries()", error
    assert took_s < 10.0


@pytest.mark.real_px4
def test_real_px4_ulog_downloads_with_mavsdk_log_files(px4_sitl_factory, tmp_path):
    """PX4 v1.17 SITL lists its ULogs; the newest, downloaded by MAVSDK, is the file in PX4's log/ (up to
    the size listed) and pyulog opens it."""
    from pyulog import ULog
    run = px4_sitl_factory(speed="4")
    got = asyncio.run(_download_all(run.mavsdk_url, tmp_path, 120.0))
    assert got, "PX4 listed no log"
    entry, data = got[-1]
    print(f"PX4 listed {len(got)} log(s); the newest: {entry.size_bytes} bytes downloaded")
    assert entry.size_bytes == len(data) > 1000
    on_disk = sorted(run.ulog_paths(), key=lambda p: p.stat().st_mtime)[-1].read_bytes()
    assert on_disk[:len(data)] == data
    copy = tmp_path / "px4.ulg"
    copy.write_bytes(data)
    ulog = ULog(str(copy))
    assert ulog.data_list and "SYS_AUTOSTART" in ulog.initial_parameters
