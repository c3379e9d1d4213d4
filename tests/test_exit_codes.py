"""One exit-code table for sim, hitl, fly and check (companion/exitcodes.py), and what `stable` means."""
import math

import numpy as np

from companion.exitcodes import ExitCode, table_markdown, with_stability
from companion.metrics import compute_metrics


def test_table_lists_every_code_once():
    table = table_markdown()
    for code in ExitCode:
        assert f"| {int(code)} | {code.name} |" in table
    assert len({int(c) for c in ExitCode}) == len(ExitCode)
    assert ExitCode.BAD_INPUT == 2 and ExitCode.LINK_LOST == 3 and ExitCode.MODE_LOST == 4
    assert with_stability(0, False) == ExitCode.UNSTABLE
    assert with_stability(6, False) == 6 and with_stability(0, True) == 0


def _hist(swing):
    t = np.arange(len(swing)) / 100.0
    return {"t_s": t, "swing_angle_deg": np.asarray(swing, float), "quad_x_m": np.zeros(len(t)),
            "quad_y_m": np.zeros(len(t))}


def test_swing_that_never_decays_is_not_stable():
    """Thesis Table 3.3: Controller C on a 0.2 m cable is unstable; a swing staying near 69 deg is
    not a stable run, a decaying one (0.6 per 2 s, Controller A on 2 m) is."""
    t = np.arange(0, 16, 0.01)
    period = 2 * math.pi * math.sqrt(0.2 / 9.81)
    sustained = 69.0 * np.abs(np.sin(2 * math.pi * t / period))
    assert compute_metrics(_hist(sustained), controller="C", scenario="x")["stable"] is False
    decaying = 75.0 * 0.6 ** (t / 2.0) * np.abs(np.sin(2 * math.pi * t / 2.9))
    assert compute_metrics(_hist(decaying), controller="A", scenario="x")["stable"] is True
    small = 3.0 * np.abs(np.sin(2 * math.pi * t / period))       # sustained but small: still stable
    assert compute_metrics(_hist(small), controller="C", scenario="x")["stable"] is True
