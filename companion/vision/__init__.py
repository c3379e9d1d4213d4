"""Downward camera on the companion: camera model (intrinsics, TOML), ArUco marker detection, frame sources."""
