"""The command-line options that choose how payload images are read, shared by ``sim``, ``hitl`` and ``fly``."""
from __future__ import annotations

import argparse


def add_image_payload_arguments(p: argparse.ArgumentParser, when: str) -> None:
    """``--camera-file``, ``--measurement``, ``--estimator``; ``when`` says when they apply (help text)."""
    p.add_argument("--camera-file", metavar="TOML", help=f"{when}: the camera's calibration file "
                   "(default companion/data/camera.toml; `slungload calibrate camera` writes one)")
    p.add_argument("--measurement", choices=("angles", "pnp"), default="angles",
                   help=f"{when}: marker centre's tan angles (eqs. 5.1-5.10) or solvePnP 3-D position")
    p.add_argument("--estimator", choices=("thesis", "kalman"), default="thesis",
                   help=f"{when}: finite difference + low-pass (thesis, eqs. 5.9-5.10) or pendulum Kalman filter")
