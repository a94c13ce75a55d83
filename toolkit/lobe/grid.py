"""Direction grids, the lobe container, the incidence frame and Church's angular factor (Eq. 42)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import ScatterkitValueError

MODELS = ("rr", "paper")


#: Polarisation treatment of :func:`brdf` by default (:data:`scatterkit.treatment.TREATMENTS`).
DEFAULT_POLARIZATION = "auto"


def direction_grid(resolution: int) -> tuple[np.ndarray, np.ndarray]:
    """Pixel-centre direction cosines covering the unit disk: ``u = e_x``, ``v = e_y``.

    Parameters
    ----------
    resolution : int
        Number of samples along each axis of the square [-1, 1]^2.

    Returns
    -------
    u, v : (resolution,) ndarray
        Centres ``-1 + (i + 1/2) 2 / resolution``.
    """
    if resolution < 2:
        raise ScatterkitValueError(f"resolution must be at least 2, got {resolution}")
    c = -1.0 + (np.arange(resolution) + 0.5) * 2.0 / resolution
    return c, c.copy()


@dataclass(frozen=True)
class Lobe:
    """Result of :func:`evaluate` at a list of directions.

    Attributes
    ----------
    brdf : (n_wavelengths, n_directions) ndarray
        BRDF in 1/sr (NaN where not propagating or not resolvable).
    albedo : (n_wavelengths,) ndarray
        Directional-hemispherical reflectance (integrated on the FFT grid).
    albedo_specular : (n_wavelengths,) ndarray
        Its coherent (specular) part, :math:`\\bar Q_{spec}|\\langle e^{-i\\gamma h}\\rangle|^2`.
    valid : (n_wavelengths, n_directions) bool ndarray
        Directions that are propagating and inside the resolvable cone.
    seconds : float
        Wall time of the evaluation.
    rel_error : (n_wavelengths, n_directions) ndarray or None
        Estimated relative error of ``brdf`` against the exact evaluation of the same
        discretised Eq. 44 (dimensionless; see :func:`brdf`, variable ``brdf_rel_error``).
    diagnostics : dict
        Counts of the route's fallbacks and clamps.
    """

    brdf: np.ndarray
    albedo: np.ndarray
    albedo_specular: np.ndarray
    valid: np.ndarray
    seconds: float
    rel_error: np.ndarray | None = None
    diagnostics: dict = field(default_factory=dict)


# -- geometry and polarisation factors ------------------------------------------------------
def _frame(theta_i: float, phi_i: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Omega'_perp, and the specular-azimuth unit vectors u_hat, v_hat (physics.md 1.3)."""
    c = np.array([math.cos(phi_i), math.sin(phi_i)])
    omega_t = math.sin(theta_i) * c
    u_hat = -c
    v_hat = np.array([-u_hat[1], u_hat[0]])  # z x u
    return omega_t, u_hat, v_hat


def _obliquity_factor(
    model: str, theta_i: float, ex: np.ndarray, ey: np.ndarray, eps: complex,
    u_hat: np.ndarray, v_hat: np.ndarray,
) -> np.ndarray:
    """The factor multiplying S / (lambda^2 A_w): C Qbar (rr) or tr[HQ(HQ)^+]/(2 ci co)."""
    from ..polarization import church_q, far_field_h, obliquity_c, q_bar

    ez = np.sqrt(np.clip(1.0 - ex * ex - ey * ey, 0.0, None))
    theta_o = np.arccos(np.clip(ez, -1.0, 1.0))
    phi_o = np.arctan2(ex * v_hat[0] + ey * v_hat[1], ex * u_hat[0] + ey * u_hat[1])
    q = church_q(theta_i, theta_o, phi_o, eps)
    if model == "rr":
        return obliquity_c(theta_i, theta_o) * q_bar(q)
    hmat = far_field_h(theta_i, theta_o, phi_o)
    hq = hmat @ q
    tr = np.einsum("...ij,...ij->...", hq, np.conj(hq)).real
    return tr / (2.0 * math.cos(theta_i) * np.maximum(ez, 1e-300))


#: Factor on the embedded estimates (interpolant differences, fourth differences) in
#: ``brdf_rel_error``: each estimates the error of the lower-order rule, and the value uses the
#: higher-order one; measured against the exact evaluation, a factor 2 brings the coverage of
#: the contract cases from 80-93 % to above 95 % (docs/brdf-accuracy.md).
ERROR_SAFETY = 2.0


#: Directions with |e_perp|^2 above this (theta_o > 63 deg) combine the gamma levels at the
#: direction itself rather than on the grid (see _evaluate_levels).
GRAZING_R2 = 0.8


#: The finer smoothing grid is used when the source kernel's radius spans fewer than this many
#: bins of the stored (twice-padded) grid at the longest wavelength: its sharp edge is then
#: under-sampled for the cubic interpolation (relative L1 error 2.9 % at 3.8 bins, 0.14 % at
#: 5.6 bins, 0.05 % at 11 bins; 0.2 % or less with the finer grid; bench_brdf_accuracy.py).
REFINE_BELOW_BINS = 6.0


#: Public names of the incidence frame and the angular factor (the inference forward model
#: evaluates them on its own direction sets).
frame = _frame
obliquity_factor = _obliquity_factor
