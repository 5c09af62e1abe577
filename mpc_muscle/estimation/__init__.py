"""Online estimation: recursive least squares (thesis section 5.5)."""

from __future__ import annotations

from .rls import RLS, RLSInfo

__all__ = ["RLS", "RLSInfo"]
