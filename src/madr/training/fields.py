"""Checks for config fields, shared by every config section (the core's and a method's own).

A check is ``check(name, value) -> str | None``: ``None`` when the value is allowed, else one line naming
the field (its dotted ``name``) and what is allowed. A section's dataclass field carries its check as
``field(metadata={"check": ...})``; ``madr.training.config`` runs them and raises ``ConfigError``.
"""
from __future__ import annotations

import math


class ConfigError(ValueError):
    """A configuration problem; the message is one line naming the field."""


def int_at_least(lo):
    def check(name, v):
        if isinstance(v, bool) or not isinstance(v, int) or v < lo:
            return f"{name} must be an integer >= {lo}, got {v!r}"
    return check


def positive_float(name, v):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
        return f"{name} must be a positive number, got {v!r}"


def fraction(name, v):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 <= v <= 1:
        return f"{name} must be a number in [0, 1], got {v!r}"


def decay(name, v):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 < v <= 1:
        return f"{name} must be a number in (0, 1], got {v!r}"


def boolean(name, v):
    if not isinstance(v, bool):  # 1 == True, so one_of((True, False)) would let 1 and 0.0 through
        return f"{name} must be true or false, got {v!r}"


def one_of(options):
    def check(name, v):
        if v not in options:
            return f"{name} must be one of {', '.join(map(str, options))}, got {v!r}"
    return check


def parse_number(raw: str):
    """``'1e-4'`` -> 1e-4, ``'3'`` -> 3; anything else is returned unchanged (the field's check names it)."""
    text = raw.strip()
    try:
        return int(text)
    except ValueError:
        pass
    try:
        return float(text)
    except ValueError:
        return raw
