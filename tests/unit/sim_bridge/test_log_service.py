"""The vehicle's log listing (sim_bridge/vehicle/log_service.py) reports a tlog being written at its size now:
the writer's buffer is flushed before the sizes are read (a fresh-clone CI run listed a 1 s old tlog as 0 bytes,
which MAVSDK refuses to download)."""
from __future__ import annotations

import struct
from types import SimpleNamespace

from companion.mavlink.transport import TlogWriter
from sim_bridge.vehicle.log_service import LogService, log_files_of


class _Link:
    def __init__(self):
        self.sent = []
        self.mav = SimpleNamespace(log_entry_encode=lambda *a: a)

    def send(self, msg):
        self.sent.append(msg)


def test_a_tlog_being_written_is_listed_at_its_size_now(tmp_path):
    path = tmp_path / "serve.tlog"
    writer = TlogWriter(path, clock=lambda: 1.0)
    frame = bytes(range(40))
    for _ in range(10):                                   # 480 bytes: well inside the file's write buffer
        writer.write(frame)
    service = LogService(log_files_of(str(path), None), flush=writer.flush)
    link = _Link()
    service.request_list(SimpleNamespace(start=0, end=0xFFFF), link)
    [(log_id, num_logs, last, _mtime, size)] = link.sent
    assert (log_id, num_logs, last) == (0, 1, 0)
    assert size == path.stat().st_size == 10 * (8 + len(frame))
    assert path.read_bytes()[:8] == struct.pack(">Q", 1_000_000)
    writer.close()


def test_the_writer_flushes_on_its_own_within_its_period(tmp_path, monkeypatch):
    """No listing asked: a frame written FLUSH_PERIOD_S after the last flush puts everything on disk."""
    import companion.mavlink.transport as transport
    now = [100.0]
    monkeypatch.setattr(transport.time, "monotonic", lambda: now[0])
    path = tmp_path / "a.tlog"
    writer = TlogWriter(path, clock=lambda: 2.0)
    writer.write(b"x" * 10)
    assert path.stat().st_size == 0                        # buffered
    now[0] += TlogWriter.FLUSH_PERIOD_S
    writer.write(b"y" * 10)
    assert path.stat().st_size == 2 * 18
    writer.close()
