"""The one root of slungload's exceptions.

``except SlungloadError`` catches every error this project raises on purpose (a bad file, a refused command,
an aborted flight, a stop no plan fits, ...), as python-control's ``ControlArgument`` family does. Each
subclass keeps the built-in base its callers already catch: ``ValueError`` for bad input, ``RuntimeError``
for a refusal by the other side, ``OSError`` for a link that cannot open. Internal control-flow exceptions
(``_CaseTimeLimit``) and pymavlink's own ``MAVError`` are not in the family.
"""
from __future__ import annotations


class SlungloadError(Exception):
    """Root of slungload's exceptions (see the module docstring)."""
