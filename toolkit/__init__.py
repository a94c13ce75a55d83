"""scatterkit: coherence-dependent surface scatter of measured height maps.

Implements the light-transport framework of Steinberg & Yan, "A Generic Framework for Physical
Light Transport", ACM Trans. Graph. 40(4), 2021, for the surface patches that profilometers,
AFMs and interferometers measure. Heavy optional libraries (pyvista, matplotlib, emcee) are
imported only by the functions that need them.
"""

from __future__ import annotations

from .errors import ScatterkitError, ScatterkitValueError, ScatterkitWarning
from .heightmap import HeightMap


def __getattr__(name: str):
    if name == "__version__":  # looked up on first use: importlib.metadata costs ~0.1 s
        from importlib.metadata import PackageNotFoundError, version

        try:
            value = version("scatterkit")
        except PackageNotFoundError:  # pragma: no cover - running from a source tree
            value = "0.0.0+unknown"
        globals()["__version__"] = value
        return value
    raise AttributeError(f"module 'scatterkit' has no attribute {name!r}")

__all__ = [
    "HeightMap",
    "ScatterkitError",
    "ScatterkitValueError",
    "ScatterkitWarning",
    "__version__",
    "brdf",
    "read",
]


def brdf(surface, source, **kwargs):
    """BRDF of a surface patch under a natural source; see :func:`scatterkit.lobe.brdf`."""
    from .lobe import brdf as _brdf

    return _brdf(surface, source, **kwargs)


def read(path, **kwargs):
    """Read a height map; alias of :func:`scatterkit.data_formats.read`."""
    from .data_formats import read as _read

    return _read(path, **kwargs)
