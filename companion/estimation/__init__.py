"""Payload state from the downward camera, eqs. (5.1)-(5.10)."""
