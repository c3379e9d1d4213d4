"""The command-line options that choose how payload images are read, shared by ``sim``, ``hitl`` and ``fly``."""
from __future__ import annotations

import argparse

#: how the marker becomes a payload position (eqs. 5.1-5.10's tan angles, or solvePnP), and how its velocity
#: is estimated (the thesis's difference + low-pass, eqs. 5.9-5.10, or a pendulum Kalman filter); the first
#: of each is the default everywhere (sim, hitl, fly, ``FlightConfig``, ``ImagePayloadSource``)
MEASUREMENTS = ("angles", "pnp")
ESTIMATORS = ("thesis", "kalman")
DEFAULT_MEASUREMENT, DEFAULT_ESTIMATOR = MEASUREMENTS[0], ESTIMATORS[0]


def add_image_payload_arguments(p: argparse.ArgumentParser, when: str) -> None:
    """``--camera-file``, ``--measurement``, ``--estimator``; ``when`` says when they apply (help text)."""
    p.add_argument("--camera-file", metavar="TOML", help=f"{when}: the camera's calibration file "
                   "(default companion/data/camera.toml; `slungload calibrate camera` writes one)")
    p.add_argument("--measurement", choices=MEASUREMENTS, default=DEFAULT_MEASUREMENT,
                   help=f"{when}: marker centre's tan angles (eqs. 5.1-5.10) or solvePnP 3-D position")
    p.add_argument("--estimator", choices=ESTIMATORS, default=DEFAULT_ESTIMATOR,
                   help=f"{when}: finite difference + low-pass (thesis, eqs. 5.9-5.10) or pendulum Kalman filter")
