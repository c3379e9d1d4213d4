"""The MAVLink dialect slungload speaks: MAVLink's ``development`` dialect, as PX4 is built with.

PX4 (v1.14 and later, and this project's v1.17 SITL) is built with ``MAVLINK_DIALECT=development``,
a superset of ``common`` that adds messages PX4 sends on every link (e.g. CURRENT_MODE,
AVAILABLE_MODES, GNSS_INTEGRITY). pymavlink ships the same dialect
(``pymavlink.dialects.v20.development``), so the transport decodes with it; every message id,
enum and constant of ``common`` is in it with the same CRC_EXTRA.

Messages PX4 sends that pymavlink 2.4.50's ``development`` does not define are counted as
``unknown_messages`` (by id in ``LinkStats.unknown_ids``): their frames are skipped whole and their
sequence numbers still count (no false loss). Measured on PX4 v1.17 SITL (offboard link): ids 8
(LINK_NODE_STATUS), 290 (ESC_INFO), 291 (ESC_STATUS), 380 (TIME_ESTIMATE_TO_TARGET), 410 (EVENT),
411 (CURRENT_EVENT_SEQUENCE).
"""
from __future__ import annotations

from pymavlink.dialects.v20 import development as mavlink2  # noqa: F401  (the dialect module)

#: message ids PX4 v1.17 SITL was seen sending that pymavlink's development dialect cannot decode
PX4_IDS_NOT_IN_PYMAVLINK = {8: "LINK_NODE_STATUS", 290: "ESC_INFO", 291: "ESC_STATUS",
                            380: "TIME_ESTIMATE_TO_TARGET", 410: "EVENT", 411: "CURRENT_EVENT_SEQUENCE"}


def message_name(msg_id: int) -> str:
    """The dialect's name of ``msg_id`` (``"UNKNOWN_<id>"`` when it has none)."""
    entry = mavlink2.mavlink_map.get(msg_id)
    if entry is not None:
        return entry.msgname
    return PX4_IDS_NOT_IN_PYMAVLINK.get(msg_id, f"UNKNOWN_{msg_id}")
