"""Desired outputs with exact derivatives: ``derivatives(t) -> (k+1, dim)``."""
from fblin_ros.references.base import Reference

__all__ = ["Reference"]
