"""The vehicle's log download service: MAVLink's log protocol, as PX4's mavlink log handler answers it.

A ground station (QGroundControl's log download, MAVSDK's ``log_files``) asks LOG_REQUEST_LIST and
gets one LOG_ENTRY per log (id from 0, num_logs, last_log_num, time_utc, size; no logs: a single
entry with num_logs 0, as PX4); LOG_REQUEST_DATA (id, ofs, count; count 0xFFFFFFFF: to the end)
is answered by LOG_DATA chunks of 90 bytes, a short (possibly empty) chunk at the end of the file;
LOG_REQUEST_END stops a transfer. Sizes are those of the listing (a log still being written is
served up to the size it was listed with).

PX4 lists the ULogs of its ``log/`` directory; ``serve`` lists the files it writes or is given:
its tlog (``--tlog``) and the ``*.ulg`` / ``*.tlog`` files of ``--log-dir``. LOG_ERASE is
acknowledged by nothing and deletes nothing (a simulator never removes a user's files).
Chunks go out at most :data:`CHUNKS_PER_TICK` per vehicle tick so that a download cannot flood the
link's socket buffer.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

#: LOG_DATA payload size (MAVLink)
CHUNK_BYTES = 90
#: LOG_DATA sent per vehicle tick of an ongoing transfer (at 100 Hz: 360 kB/s)
CHUNKS_PER_TICK = 40
_ALL = 0xFFFFFFFF


@dataclass
class _Transfer:
    link: object
    target: tuple[int, int]
    log_id: int
    path: Path
    offset: int
    end: int


class LogService:
    """LOG_REQUEST_LIST / LOG_REQUEST_DATA / LOG_REQUEST_END over the files ``files()`` names."""

    def __init__(self, files: Callable[[], list[Path]], flush: Callable[[], None] = lambda: None):
        self._files = files
        self._flush = flush            # the logs being written put on disk first: a listing gives their size now
        self._listing: list[tuple[Path, int, int]] = []      # (path, size, mtime) as last listed
        self._transfer: _Transfer | None = None
        self.counters = {"log_lists": 0, "log_chunks": 0}

    def _list(self) -> list[tuple[Path, int, int]]:
        self._flush()
        out = []
        for p in self._files():
            try:
                st = p.stat()
            except OSError:
                continue
            out.append((p, st.st_size, int(st.st_mtime)))
        return out

    def request_list(self, msg, link) -> None:
        self.counters["log_lists"] += 1
        self._listing = self._list()
        n = len(self._listing)
        mav = link.mav
        if n == 0:
            link.send(mav.log_entry_encode(0, 0, 0, 0, 0))
            return
        last = min(int(msg.end), n - 1)
        for i in range(max(int(msg.start), 0), last + 1):
            _, size, mtime = self._listing[i]
            link.send(mav.log_entry_encode(i, n, n - 1, mtime, size))

    def request_data(self, msg, link) -> None:
        log_id = int(msg.id)
        if not self._listing:
            self._listing = self._list()
        if not 0 <= log_id < len(self._listing):
            self._transfer = None
            link.send(link.mav.log_data_encode(log_id, int(msg.ofs), 0, bytes(CHUNK_BYTES)))
            return
        path, size, _ = self._listing[log_id]
        ofs = min(int(msg.ofs), size)
        count = int(msg.count)
        end = size if count == _ALL else min(size, ofs + count)
        self._transfer = _Transfer(link, (msg.get_srcSystem(), msg.get_srcComponent()), log_id, path, ofs, end)
        if ofs >= end:                       # nothing to send: one empty chunk says so
            self._send_chunk(b"")
            self._transfer = None

    def request_end(self, msg, link) -> None:
        self._transfer = None

    def tick(self) -> None:
        """Send the next chunks of the running transfer (called once per vehicle tick)."""
        tr = self._transfer
        if tr is None:
            return
        try:
            with open(tr.path, "rb") as f:
                f.seek(tr.offset)
                for _ in range(CHUNKS_PER_TICK):
                    want = min(CHUNK_BYTES, tr.end - tr.offset)
                    data = f.read(want) if want > 0 else b""
                    self._send_chunk(data)
                    tr.offset += len(data)
                    if len(data) < CHUNK_BYTES or tr.offset >= tr.end:
                        if len(data) == CHUNK_BYTES:          # ended on a chunk boundary: an empty one closes
                            self._send_chunk(b"")
                        self._transfer = None
                        return
        except OSError:
            self._send_chunk(b"")
            self._transfer = None

    def _send_chunk(self, data: bytes) -> None:
        tr = self._transfer
        self.counters["log_chunks"] += 1
        tr.link.send(tr.link.mav.log_data_encode(tr.log_id, tr.offset, len(data), data.ljust(CHUNK_BYTES, b"\0")))


def log_files_of(tlog_path: str | None, log_dir: str | None) -> Callable[[], list[Path]]:
    """The files a vehicle lists: its tlog, then the logs of ``log_dir`` (oldest first, as PX4 numbers them)."""
    def files() -> list[Path]:
        out: list[Path] = []
        if tlog_path:
            out.append(Path(tlog_path))
        if log_dir and os.path.isdir(log_dir):
            found = [p for p in Path(log_dir).rglob("*") if p.suffix in (".ulg", ".tlog") and p.is_file()]
            out += sorted((p for p in found if p not in out), key=lambda p: (p.stat().st_mtime, str(p)))
        return out
    return files
