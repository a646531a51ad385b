"""Shared validation of the planners' frozen config dataclasses (:class:`planners.tracker.TrackerConfig`,
:class:`planners.behaviour.AssessmentConfig`): number checks and construction from a dict."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import fields, is_dataclass
from typing import Any, TypeVar

import numpy as np

T = TypeVar("T")

__all__ = ["FromDictMixin", "check_number", "dataclass_from_dict"]


def check_number(owner: str, name: str, value: Any, low: float, inclusive: bool) -> None:
    """``ValueError`` unless ``value`` is a finite real number (not a bool) in ``[low, inf)``
    (``inclusive``) or ``(low, inf)``; the message names ``owner.name``, the range and the value."""
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)
    ok = ok and math.isfinite(value) and (value >= low if inclusive else value > low)
    if not ok:
        rng = f"[{low}, inf)" if inclusive else f"({low}, inf)"
        raise ValueError(f"{owner}.{name} must be a finite number in {rng}, got {value!r}")


def dataclass_from_dict(cls: type[T], config: Mapping[str, Any]) -> T:
    """``cls(**config)`` for a dataclass ``cls``; an unknown key raises ``ValueError`` naming it and
    the allowed keys (the dataclass validates the values), a non-mapping ``config`` ``TypeError``."""
    if not (isinstance(cls, type) and is_dataclass(cls)):
        raise TypeError(f"dataclass_from_dict needs a dataclass type, got {cls!r}")
    if not isinstance(config, Mapping):
        raise TypeError(f"{cls.__name__}.from_dict needs a dict, got {type(config).__name__}")
    allowed = {f.name for f in fields(cls)}
    unknown = set(config) - allowed
    if unknown:
        raise ValueError(f"unknown {cls.__name__} key(s) {sorted(unknown)}; allowed: {sorted(allowed)}")
    return cls(**config)


class FromDictMixin:
    """Adds ``from_dict`` (:func:`dataclass_from_dict`) to a config dataclass."""

    @classmethod
    def from_dict(cls: type[T], config: Mapping[str, Any]) -> T:
        """Build from a dict; an unknown key raises ``ValueError`` naming it and the allowed keys."""
        return dataclass_from_dict(cls, config)
