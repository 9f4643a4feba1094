"""Validation helpers for the settings dataclasses (raise ValueError naming field and value)."""

from __future__ import annotations

import math


def require_positive(owner: object, names: tuple[str, ...], prefix: str = "") -> None:
    """Raise ``ValueError`` unless every field ``names`` of ``owner`` is a finite number > 0."""
    for name in names:
        value = getattr(owner, name)
        if (isinstance(value, bool) or not isinstance(value, (int, float))
                or not math.isfinite(value) or value <= 0):
            raise ValueError(f"{prefix}{name} must be a positive number, got {value!r}")


def require_non_negative(owner: object, names: tuple[str, ...], prefix: str = "") -> None:
    """Raise ``ValueError`` unless every field ``names`` of ``owner`` is a finite number >= 0."""
    for name in names:
        value = getattr(owner, name)
        if (isinstance(value, bool) or not isinstance(value, (int, float))
                or not math.isfinite(value) or value < 0):
            raise ValueError(f"{prefix}{name} must be a number >= 0, got {value!r}")


def require_int_at_least(owner: object, names: tuple[str, ...], minimum: int,
                         prefix: str = "") -> None:
    """Raise ``ValueError`` unless every field ``names`` of ``owner`` is an integer (not a
    bool) >= ``minimum``."""
    for name in names:
        value = getattr(owner, name)
        if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
            raise ValueError(f"{prefix}{name} must be an integer >= {minimum}, got {value!r}")


def require_each_of(values, allowed, what: str) -> None:
    """Raise ``ValueError`` naming the first of ``values`` that is not one of ``allowed``
    (``what``: the kind of value, e.g. ``"loop plant"``)."""
    for value in values:
        if value not in allowed:
            raise ValueError(f"unknown {what} {value!r}; choose from {', '.join(allowed)}")
