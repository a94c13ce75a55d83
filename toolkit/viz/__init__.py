"""Figures of scatterkit results (matplotlib, imported lazily inside each function)."""

from __future__ import annotations

from .flatland_figure import flatland_validation_figure

__all__ = ["flatland_validation_figure"]
