"""Strict JSON for every file hqsym writes: a non-finite number becomes ``null``, never a bare
``NaN`` that other JSON readers reject."""

from __future__ import annotations

import json
import math
from typing import Any

__all__ = ["dumps", "strict"]


def strict(obj: Any) -> Any:
    """``obj`` with every non-finite float (numpy's included) replaced by ``None``."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: strict(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [strict(v) for v in obj]
    return obj


def dumps(obj: Any, indent: int | None = 2) -> str:
    """``json.dumps`` of :func:`strict` ``(obj)``, refusing NaN (``default=str`` for the rest)."""
    return json.dumps(strict(obj), indent=indent, default=str, allow_nan=False)
