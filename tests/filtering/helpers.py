"""Constants shared by the filter's tests."""

from __future__ import annotations

FLOOR = 1e-5
