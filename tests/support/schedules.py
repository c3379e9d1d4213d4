"""Schedule files the flight tests write: one hop north (thesis sec. 5.1's point-to-point maneuver)."""
from __future__ import annotations


def hop(*, north_m: float, duration_s: float, kind: str = "zv", start_s: float = 0.5, name: str = "hop") -> str:
    """A schedule of one maneuver ``north_m`` north, shaped with ``kind``, from rest to rest."""
    return (f'name = "{name}"\n[shaper]\nkind = "{kind}"\n[[maneuver]]\nstart_s = {start_s}\n'
            f"duration_s = {duration_s}\nposition_m = [{north_m}, 0.0, 0.0]\n")
