"""One exit-code table for sim, hitl, fly and check (companion/exitcodes.py), and what `stable` means."""
import math

import numpy as np
import pytest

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


def test_one_exception_root_and_the_built_in_bases_callers_catch():
    """Every public exception class of the project derives from ``companion.errors.SlungloadError`` (read from the
    AST: a class whose name ends in Error, Refused, Rejected or Abort), and the families keep their built-in base:
    bad input is a ValueError, a refusal a RuntimeError, a link that cannot open an OSError."""
    import ast
    from pathlib import Path

    from calibration.csvsource import CalibrationInputError
    from companion.config import FieldError
    from companion.errors import SlungloadError
    from companion.mavlink.flight_config import FlightAbort
    from companion.mavlink.link import CommandError
    from companion.mavlink.transport import LinkOpenError
    from companion.shaped_stop import StopRefused

    root = Path(__file__).resolve().parents[3]
    missing = []
    for pkg in ("companion", "sim_bridge", "calibration", "tools"):
        for f in (root / pkg).rglob("*.py"):
            for node in ast.walk(ast.parse(f.read_text())):
                if (isinstance(node, ast.ClassDef) and not node.name.startswith("_")
                        and node.name.endswith(("Error", "Refused", "Rejected", "Abort"))
                        and node.name not in ("MAVError", "SlungloadError")   # pymavlink's dialect code; the root
                        and "SlungloadError" not in {ast.unparse(b) for b in node.bases}):
                    missing.append(f"{f.relative_to(root)}:{node.lineno} {node.name}")
    assert missing == [], missing
    assert issubclass(FieldError, ValueError) and issubclass(StopRefused, ValueError)
    assert issubclass(CalibrationInputError, ValueError) and issubclass(CommandError, RuntimeError)
    assert issubclass(LinkOpenError, OSError)
    for cls in (FieldError, StopRefused, CalibrationInputError, CommandError, LinkOpenError, FlightAbort):
        assert issubclass(cls, SlungloadError)


def test_flight_abort_carries_an_exit_code():
    from companion.exitcodes import ExitCode
    from companion.mavlink.flight_config import FlightAbort

    a = FlightAbort(6, "envelope: swing_deg 31 deg > 30 deg")
    assert a.code is ExitCode.ENVELOPE_BREACH and a.code == 6 and f"{a.code}" == "6" and str(a) == a.reason
    with pytest.raises(ValueError):
        FlightAbort(42, "no such exit code")
