"""Checks of settings shared by many modules, each refusing a value with a ``ValueError`` that names it."""

from __future__ import annotations

import math
import numbers


def check_learning_rate(learning_rate: float, name: str = "learning_rate") -> None:
    """Refuse a learning rate that is not a positive, finite number (a ``ValueError`` naming ``name``)."""
    if not (math.isfinite(learning_rate) and learning_rate > 0):
        raise ValueError(f"{name} must be positive, not {learning_rate}")


def check_positive_int(value: int, name: str) -> None:
    """
    Refuse a count that is not a positive integer (a ``ValueError`` naming ``name``). A float is refused too,
    even ``5.0``: ``range`` and array sizes would refuse it later, far from where it was given.

    :param value: the count
    :param name: how to name it in the message
    """
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value <= 0:
        raise ValueError(f"{name} must be a positive integer, not {value!r}")


def check_non_negative_int(value: int, name: str) -> None:
    """Refuse a count that is not a non-negative integer (a ``ValueError`` naming ``name``), as
    :func:`check_positive_int` but allowing 0."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 0:
        raise ValueError(f"{name} must be a non-negative integer, not {value!r}")
