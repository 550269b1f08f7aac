"""The one way a pydantic ``ValidationError`` becomes a reason a person reads.

Every edge that validates (parameter changes, scenario files, JSON-bodied messages, a ROS scan
from the car) refuses with the same shape of text: ``field.path: message`` per problem, joined by
``; ``.
"""

from __future__ import annotations

from pydantic import ValidationError


def format_validation_error(exc: ValidationError, root: str = "", limit: int | None = None) -> str:
    """``a.b: msg; c: msg`` for each error of ``exc``.

    Args:
        exc: The pydantic error.
        root: Name used for an error of the whole object (an empty ``loc``), e.g. ``"params"``.
        limit: Report at most this many errors (None: all); a scan can break thousands of fields.

    Returns:
        The problems, ``"; "``-joined.
    """
    errors = exc.errors()
    if limit is not None:
        errors = errors[:limit]
    return "; ".join(f"{'.'.join(map(str, e['loc'])) or root}: {e['msg']}" for e in errors)
