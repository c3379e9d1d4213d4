"""The MAVLink dialect slungload speaks: MAVLink's ``development`` dialect, as PX4 is built with.

PX4 (v1.14 and later, and this project's v1.17 SITL) is built with ``MAVLINK_DIALECT=development``,
a superset of ``common`` that adds messages PX4 sends on every link (e.g. CURRENT_MODE,
AVAILABLE_MODES, GNSS_INTEGRITY). pymavlink ships the same dialect
(``pymavlink.dialects.v20.development``), so the transport decodes with it; every message id,
enum and constant of ``common`` is in it with the same CRC_EXTRA.

PX4 also sends messages pymavlink 2.4.50's ``development`` does not define (measured on PX4 v1.17
SITL's offboard link): ids 8 (LINK_NODE_STATUS), 290 (ESC_INFO), 291 (ESC_STATUS), 380
(TIME_ESTIMATE_TO_TARGET), 410 (EVENT), 411 (CURRENT_EVENT_SEQUENCE). They are defined in
``px4_messages.xml`` (generated into ``px4_messages.py`` by pymavlink's mavgen; each CRC_EXTRA checked
against PX4's frames) and added to the dialect's message table here, so they decode. Any other id
the dialect does not define is counted as ``unknown_messages`` (by id in ``LinkStats.unknown_ids``):
its frame is skipped whole and its sequence number still counts (no false loss).
"""
from __future__ import annotations

from pymavlink.dialects.v20 import development as mavlink2  # noqa: F401  (the dialect module)

from companion.mavlink import px4_messages as _px4

for _mid, _cls in _px4.mavlink_map.items():      # pymavlink's decoder reads the module's own table
    mavlink2.mavlink_map.setdefault(_mid, _cls)


def message_name(msg_id: int) -> str:
    """The dialect's name of ``msg_id`` (``"UNKNOWN_<id>"`` when it has none)."""
    entry = mavlink2.mavlink_map.get(msg_id)
    return entry.msgname if entry is not None else f"UNKNOWN_{msg_id}"
