"""Every number a Snapshot reports is finite (never NaN or Inf, the sensors' too)."""

from __future__ import annotations

import enum
import math


def non_finite_fields(value, name: str = "snapshot") -> list[str]:
    """Dotted names of the non-finite floats in a (nested) NamedTuple / tuple of numbers."""
    if isinstance(value, float):
        return [] if math.isfinite(value) else [f"{name} = {value!r}"]
    if isinstance(value, (bool, int, str, enum.Enum)) or value is None:
        return []
    if isinstance(value, tuple):
        fields = getattr(value, "_fields", None) or [str(i) for i in range(len(value))]
        return [bad for f, v in zip(fields, value) for bad in non_finite_fields(v, f"{name}.{f}")]
    raise TypeError(f"{name}: unexpected {type(value).__name__}")


def assert_snapshot_finite(snap) -> None:
    bad = non_finite_fields(snap)
    assert not bad, bad
