"""The sweep specification: grids of incidence and coherence, and the surface digest."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from ..errors import ScatterkitError, ScatterkitValueError


class SweepError(ScatterkitError):
    """A sweep stopped; the chunks finished so far are kept and a rerun resumes."""


# -- grids -----------------------------------------------------------------------------------
def parse_grid(text: str, *, parse: Callable[[str], float] = float) -> np.ndarray:
    """Parse ``START:STOP:N`` (linear), ``START:STOP:N:log``, ``a,b,c`` or one value.

    Parameters
    ----------
    text : str
        The grid; both ends are included (``0:80:9`` gives 0, 10, ..., 80).
    parse : callable
        Turns one field into a float (e.g. :func:`scatterkit.units.parse_length` for lengths).

    Returns
    -------
    (n,) ndarray of float

    Examples
    --------
    >>> parse_grid("0:80:9").tolist()[:3]
    [0.0, 10.0, 20.0]
    >>> parse_grid("1:100:3:log").round(6).tolist()
    [1.0, 10.0, 100.0]
    """
    parts = [p.strip() for p in str(text).split(":")]
    try:
        if len(parts) == 1:
            values = np.array([parse(p) for p in parts[0].split(",") if p.strip()], dtype=float)
        elif len(parts) in (3, 4):
            start, stop, n = parse(parts[0]), parse(parts[1]), int(parts[2])
            if n < 1:
                raise ScatterkitValueError(f"grid {text!r}: N must be at least 1, got {n}")
            if len(parts) == 4:
                if parts[3].lower() not in ("log", "geom"):
                    raise ScatterkitValueError(
                        f"grid {text!r}: the fourth field must be 'log', got {parts[3]!r}")
                if start <= 0 or stop <= 0:
                    raise ScatterkitValueError(
                        f"grid {text!r}: a log grid needs positive ends, got {start}, {stop}")
                values = np.geomspace(start, stop, n)
            else:
                values = np.linspace(start, stop, n)
        else:
            raise ScatterkitValueError(
                f"grid {text!r} must read START:STOP:N, START:STOP:N:log, a,b,c or one value")
    except ScatterkitValueError:
        raise
    except ValueError as exc:
        raise ScatterkitValueError(f"cannot read grid {text!r}: {exc}") from None
    if values.size == 0 or not np.all(np.isfinite(values)):
        raise ScatterkitValueError(f"grid {text!r} has no finite value")
    return values


# -- the sweep specification -----------------------------------------------------------------
@dataclass(frozen=True)
class TableSpec:
    """Everything that defines a table except the surface (SI units, plain types).

    Attributes
    ----------
    theta_i_rad : tuple of float
        Incidence polar angles, rad, in [0, pi/2).
    phi_i_rad : float
        Incidence azimuth from the map's +x axis, rad.
    source_ratio : tuple of float
        :math:`\\rho/s` of each source, in [0, 1).
    source_distance_m : tuple of float or None
        The distances the ratios came from (with ``source_radius_m``), metres.
    source_radius_m : float or None
        Source radius, metres, when the sweep is over distances.
    wavelengths_m, edges_m : tuple of float
        Wavelengths (n) and bin edges (n + 1), metres.
    eps_real, eps_imag : tuple of float
        Permittivity of the material at each wavelength.
    material : str
        Its name.
    spectrum : str
        Illuminant of the luminance channel.
    resolution : int
        Direction-cosine samples per axis.
    kernel, model, window : str
        Source kernel, BRDF model, field window (see :func:`scatterkit.lobe.brdf`).
    polarization : str
        Polarisation treatment (:data:`scatterkit.treatment.TREATMENTS`; default that of
        :func:`scatterkit.lobe.brdf`).
    rtol : float
        Target relative error of the fast route.
    sources_per_chunk : int
        Sources per task (one incidence each).
    """

    theta_i_rad: tuple[float, ...]
    phi_i_rad: float
    source_ratio: tuple[float, ...]
    source_distance_m: tuple[float, ...] | None
    source_radius_m: float | None
    wavelengths_m: tuple[float, ...]
    edges_m: tuple[float, ...]
    eps_real: tuple[float, ...]
    eps_imag: tuple[float, ...]
    material: str
    spectrum: str
    resolution: int
    kernel: str = "ball"
    model: str = "rr"
    window: str = "hann"
    rtol: float = 0.01
    sources_per_chunk: int = 0
    polarization: str = "auto"

    @property
    def eps(self) -> np.ndarray:
        """Complex permittivity per wavelength."""
        return np.asarray(self.eps_real) + 1j * np.asarray(self.eps_imag)

    def chunks(self) -> list[tuple[int, tuple[int, ...]]]:
        """(incidence index, source indices) of every task, incidence-major."""
        n_src = len(self.source_ratio)
        per = self.sources_per_chunk or n_src
        return [(i, tuple(range(j, min(j + per, n_src))))
                for i in range(len(self.theta_i_rad)) for j in range(0, n_src, per)]

    def digest(self, surface_digest: str) -> str:
        """SHA-256 of the specification and the surface: the identity of a sweep."""
        text = json.dumps({"spec": asdict(self), "surface": surface_digest}, sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()

    def nbytes(self) -> int:
        """Bytes of the ``brdf`` and ``brdf_rel_error`` variables of the table (float32)."""
        return (8 * len(self.theta_i_rad) * len(self.source_ratio) * len(self.wavelengths_m)
                * self.resolution**2)


def _surface_digest(hm: Any) -> str:
    digest = hashlib.sha256()
    digest.update(np.ascontiguousarray(hm.heights_m, dtype=np.float64).tobytes())
    digest.update(repr((hm.shape, float(hm.pitch_x_m), float(hm.pitch_y_m))).encode())
    return digest.hexdigest()
