"""Polarimetric output of a lobe: the 4x4 Mueller-matrix BRDF and the Stokes BRDF of a given beam.

The engine (:mod:`scatterkit.lobe`, Eqs. 42-44 of Steinberg & Yan 2021) writes the BRDF for
natural light as the phase-screen power times an angular factor,

.. math:: f = \\frac{S_\\gamma(\\mathbf G_0)}{\\lambda^2 A_w}\\,F,\\qquad F = C\\bar Q
          \\quad(\\text{Church, App. D}),

and the polarimetric counterpart of the same lobe replaces the scalar factor by its Mueller form,
:math:`\\mathbf M_F = C\\,\\mathbf M(\\mathbf Q)` (:func:`scatterkit.polarization.
church_factor_mueller`), whose :math:`(0,0)` element is :math:`C\\bar Q` itself. Everything
that multiplies the factor (the phase-screen power, the source's coherence, the white-furnace
energy normalisation of :func:`scatterkit.regime.energy_normalisation`, Smith's
shadowing-masking of the tangent-plane treatment) is one scalar per direction and wavelength, so

.. math:: \\mathbf f = f\\,\\frac{\\mathbf M_F}{(\\mathbf M_F)_{00}}

exactly, and the element :math:`f_{00}` *is* the scalar ``brdf`` (it is copied, not recomputed:
the two can never disagree). :func:`mueller_factor` is the registry of the factors by treatment
name (:data:`MUELLER_FACTORS`): ``"church"`` (the default of the wave route), ``"kirchhoff"``
(Fresnel at the specular facet, :func:`scatterkit.polarization.kirchhoff_factor_mueller`; also
the geometric route's facet model), ``"paper"`` (the paper-literal :math:`\\mathbf{HQ}` form of
``model="paper"``). A lobe that mixes two treatments direction by direction (the regime bridge)
passes the share of its scalar value that the second treatment carries (``kirchhoff_share``)
and gets the same mixture of the two normalised matrices.

Conventions (docs/polarimetric.md)
----------------------------------
Stokes vectors are SCATMECH's, in the s/p bases of :mod:`scatterkit.polarization` (physics
reference Sec. 1.4): for a propagation direction :math:`\\hat k`, :math:`\\hat s = \\hat z
\\times\\hat k/|\\hat z\\times\\hat k|` and :math:`\\hat p = \\hat k\\times\\hat s`; the incident
beam propagates along :math:`-\\Omega'` (so :math:`\\hat s_i = \\hat v = \\hat z\\times\\hat u`,
:math:`\\hat u` the forward azimuth of the plane of incidence, also at normal incidence, where
:math:`\\phi_i` fixes the plane), the scattered beam along :math:`\\hat e` (:math:`\\hat s_o =
\\hat v` at the normal). With Jones vectors :math:`(E_s, E_p)`,
:math:`S = (|E_s|^2+|E_p|^2,\\ |E_s|^2-|E_p|^2,\\ 2\\,\\mathrm{Re}\\,E_sE_p^*,\\
2\\,\\mathrm{Im}\\,E_s^*E_p)`. ``mueller[..., row, col]`` takes the incident Stokes vector
(index ``col``, per unit incident irradiance :math:`S_0`) to the scattered radiance's (index
``row``), in 1/sr: for natural light :math:`(1, 0, 0, 0)` the scattered Stokes BRDF is the
first column, and its first element is ``brdf``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from .errors import ScatterkitValueError

__all__ = [
    "MUELLER_ATTRS",
    "MUELLER_FACTORS",
    "STOKES_CONVENTION",
    "add_polarimetric",
    "check_stokes",
    "lobe_mueller",
    "mueller_bytes",
    "mueller_factor",
    "normalised_mueller",
    "outgoing_angles",
    "polarimetric_summary",
    "realisability_defect",
    "treatment_of",
]

#: The Stokes convention, as written into the files' attributes.
STOKES_CONVENTION = (
    "NIST SCATMECH: Jones vectors (E_s, E_p), S = (|E_s|^2 + |E_p|^2, |E_s|^2 - |E_p|^2, "
    "2 Re(E_s conj(E_p)), 2 Im(conj(E_s) E_p))")

#: The s/p frames, as written into the files' attributes.
SP_FRAMES = (
    "s = z x k / |z x k|, p = k x s for the propagation direction k (incident: k = -Omega', "
    "toward the surface; scattered: k = e, toward the viewer); s_i = v_hat = z x u_hat, u_hat "
    "the forward azimuth of the plane of incidence (-Omega'_perp, or from phi_i at normal "
    "incidence); s_o = v_hat where e is the normal (physics.md 1.3-1.4)")

#: Attributes of the ``mueller`` variable (with ``treatment`` added per lobe).
MUELLER_ATTRS = {
    "units": "1/sr",
    "long_name": "Mueller-matrix BRDF (row: scattered Stokes index, col: incident Stokes index)",
    "stokes_convention": STOKES_CONVENTION,
    "frames": SP_FRAMES,
    "natural_light": "mueller[..., 0, 0] is brdf (natural incident light, polarisation-blind "
                     "detection), copied, not recomputed",
}


# -- the factors by treatment ---------------------------------------------------------------
def _church(theta_i: Any, theta_o: Any, phi_o: Any, eps: Any) -> np.ndarray:
    from .polarization import church_factor_mueller

    return church_factor_mueller(theta_i, theta_o, phi_o, eps)


def _kirchhoff(theta_i: Any, theta_o: Any, phi_o: Any, eps: Any) -> np.ndarray:
    from .polarization import kirchhoff_factor_mueller

    return kirchhoff_factor_mueller(theta_i, theta_o, phi_o, eps)


def _paper(theta_i: Any, theta_o: Any, phi_o: Any, eps: Any) -> np.ndarray:
    """:math:`\\mathbf M(\\mathbf{HQ})/(\\cos\\theta_i\\cos\\theta_o)`: the Mueller form of the
    paper-literal factor :math:`\\mathrm{tr}[\\mathbf{HQ}(\\mathbf{HQ})^\\dagger]/(2\\cos\\theta_i
    \\cos\\theta_o)` (``model="paper"``; its (0, 0) element is that factor)."""
    from .polarization import church_q, far_field_h, mueller_from_jones

    hq = far_field_h(theta_i, theta_o, phi_o) @ church_q(theta_i, theta_o, phi_o, eps)
    cc = np.cos(np.asarray(theta_i, dtype=float)) * np.cos(np.asarray(theta_o, dtype=float))
    return mueller_from_jones(hq) / np.maximum(cc, 1e-300)[..., None, None]


#: Mueller forms of the angular factors, by treatment name: ``f(theta_i, theta_o, phi_o, eps)``
#: (angles in rad, relative permittivity) -> (..., 4, 4), dimensionless; element (0, 0) is the
#: scalar factor the engine multiplies :math:`S_\\gamma/(\\lambda^2A_w)` by.
MUELLER_FACTORS: dict[str, Callable[..., np.ndarray]] = {
    "church": _church,
    "kirchhoff": _kirchhoff,
    "paper": _paper,
}


def mueller_factor(treatment: str, theta_i_rad: Any, theta_o_rad: Any, phi_o_rad: Any,
                   eps: Any) -> np.ndarray:
    """The Mueller form of a treatment's angular factor (:data:`MUELLER_FACTORS`), (..., 4, 4).

    Parameters
    ----------
    treatment : {"church", "kirchhoff", "paper"}
        Church's first-order factor :math:`C\\mathbf M(\\mathbf Q)`, the tangent-plane factor
        :math:`K\\mathbf M(\\mathbf J_{\\rm facet})` or the paper-literal
        :math:`\\mathbf M(\\mathbf{HQ})/(\\cos\\theta_i\\cos\\theta_o)`.
    theta_i_rad, theta_o_rad : array_like of float
        Incidence and viewing polar angles in [0, pi/2], rad.
    phi_o_rad : array_like of float
        Viewing azimuth from the forward half of the plane of incidence, rad.
    eps : array_like of complex
        Relative permittivity (Im >= 0). All inputs broadcast.
    """
    try:
        fn = MUELLER_FACTORS[treatment]
    except KeyError:
        raise ScatterkitValueError(
            f"no Mueller factor for treatment {treatment!r}; expected one of "
            f"{tuple(MUELLER_FACTORS)}") from None
    return fn(theta_i_rad, theta_o_rad, phi_o_rad, eps)


def normalised_mueller(treatment: str, theta_i_rad: Any, theta_o_rad: Any, phi_o_rad: Any,
                       eps: Any) -> np.ndarray:
    """:math:`\\mathbf M_F/(\\mathbf M_F)_{00}` (dimensionless, (..., 4, 4)); zero where the
    factor itself is zero (then every element is: a Jones factor's :math:`|M_{ij}|\\le M_{00}`)."""
    m = mueller_factor(treatment, theta_i_rad, theta_o_rad, phi_o_rad, eps)
    m00 = m[..., :1, :1]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(m00 > 0, m / np.where(m00 > 0, m00, 1.0), 0.0)


# -- a lobe -------------------------------------------------------------------------------------
def outgoing_angles(theta_i_rad: float, phi_i_rad: float, ex: Any, ey: Any
                    ) -> tuple[np.ndarray, np.ndarray]:
    """(theta_o, phi_o) in rad of map-frame direction cosines, :math:`\\phi_o` from the forward
    azimuth :math:`\\hat u = -(\\cos\\phi_i, \\sin\\phi_i)` toward :math:`\\hat v = \\hat z
    \\times\\hat u` (as :func:`scatterkit.lobe.grid._obliquity_factor`)."""
    del theta_i_rad  # the frame depends on the azimuth only (physics.md 1.3)
    ex = np.asarray(ex, dtype=float)
    ey = np.asarray(ey, dtype=float)
    u_hat = (-math.cos(phi_i_rad), -math.sin(phi_i_rad))
    v_hat = (-u_hat[1], u_hat[0])
    ez = np.sqrt(np.clip(1.0 - ex * ex - ey * ey, 0.0, None))
    theta_o = np.arccos(np.clip(ez, -1.0, 1.0))
    phi_o = np.arctan2(ex * v_hat[0] + ey * v_hat[1], ex * u_hat[0] + ey * u_hat[1])
    return theta_o, phi_o


def check_stokes(stokes: Any) -> np.ndarray:
    """An incident Stokes vector, normalised to :math:`S_0 = 1` ((4,) float).

    Raises
    ------
    ScatterkitValueError
        Unless four finite numbers with :math:`S_0 > 0` and
        :math:`S_1^2+S_2^2+S_3^2 \\le S_0^2` (a degree of polarisation of at most 1).
    """
    try:
        s = np.asarray(stokes, dtype=float).ravel()
    except (TypeError, ValueError):
        raise ScatterkitValueError(
            f"a Stokes vector is four numbers S0,S1,S2,S3, got {stokes!r}") from None
    if s.size != 4 or not np.all(np.isfinite(s)):
        raise ScatterkitValueError(
            f"a Stokes vector is four finite numbers S0,S1,S2,S3, got {s.tolist()}")
    if not s[0] > 0:
        raise ScatterkitValueError(f"the Stokes vector's S0 (intensity) must be positive, got "
                                   f"{s[0]:g}")
    dop = math.sqrt(float(s[1] ** 2 + s[2] ** 2 + s[3] ** 2)) / s[0]
    if dop > 1.0 + 1e-9:
        raise ScatterkitValueError(
            f"the Stokes vector {s.tolist()} has a degree of polarisation {dop:.4g} > 1: "
            "S1^2 + S2^2 + S3^2 must not exceed S0^2")
    return s / s[0]


def lobe_mueller(brdf: np.ndarray, *, theta_i_rad: float, phi_i_rad: float, ex: Any, ey: Any,
                 eps: Any, treatment: str = "church", kirchhoff_share: np.ndarray | None = None,
                 stokes: Sequence[float] | None = None, keep_mueller: bool = True,
                 ) -> tuple[np.ndarray | None, np.ndarray | None]:
    """Mueller-matrix BRDF of a scalar lobe, and optionally its Stokes BRDF for one beam.

    Parameters
    ----------
    brdf : (n_wavelengths, n_directions) ndarray
        The lobe for natural light, 1/sr (NaN where not resolvable).
    theta_i_rad, phi_i_rad : float
        Incidence (direction toward the source), rad.
    ex, ey : (n_directions,) array_like
        Outgoing direction cosines in the map frame.
    eps : (n_wavelengths,) array_like of complex
        Relative permittivity per wavelength.
    treatment : str
        Key of :data:`MUELLER_FACTORS` (the factor the lobe was made with).
    kirchhoff_share : (n_wavelengths, n_directions) ndarray, optional
        For a lobe mixing Church's and the tangent-plane factor: the fraction of each value
        carried by the tangent-plane term (then ``treatment`` is ignored).
    stokes : (4,) sequence of float, optional
        Incident Stokes vector (normalised to S0 = 1 here, :func:`check_stokes`).
    keep_mueller : bool
        Return the Mueller matrices (False: only the Stokes BRDF, computed per wavelength).

    Returns
    -------
    mueller : (n_wavelengths, n_directions, 4, 4) ndarray or None
        1/sr; ``mueller[..., 0, 0]`` is ``brdf`` itself; NaN where ``brdf`` is NaN.
    brdf_stokes : (n_wavelengths, n_directions, 4) ndarray or None
        ``mueller @ stokes``, 1/sr per unit incident irradiance: element 0 is the BRDF for that
        beam and polarisation-blind detection, elements 1-3 the scattered light's polarised
        parts.

    Memory: 128 bytes per value of ``brdf`` for the result and about 600 bytes per direction
    of temporaries (one wavelength at a time); :func:`mueller_bytes`.
    """
    brdf = np.asarray(brdf, dtype=float)
    n_wl, n_dir = brdf.shape
    theta_o, phi_o = outgoing_angles(theta_i_rad, phi_i_rad, ex, ey)
    eps = np.broadcast_to(np.asarray(eps, dtype=complex), (n_wl,))
    s_in = None if stokes is None else check_stokes(stokes)
    mueller = np.empty((n_wl, n_dir, 4, 4)) if keep_mueller else None
    out_s = np.empty((n_wl, n_dir, 4)) if s_in is not None else None
    for il in range(n_wl):
        if kirchhoff_share is None:
            norm = normalised_mueller(treatment, theta_i_rad, theta_o, phi_o, complex(eps[il]))
        else:
            share = np.asarray(kirchhoff_share[il], dtype=float)[:, None, None]
            norm = ((1.0 - share) * normalised_mueller("church", theta_i_rad, theta_o, phi_o,
                                                       complex(eps[il]))
                    + share * normalised_mueller("kirchhoff", theta_i_rad, theta_o, phi_o,
                                                 complex(eps[il])))
        m = brdf[il][:, None, None] * norm
        m[:, 0, 0] = brdf[il]  # the scalar lobe itself (to the last bit)
        if mueller is not None:
            mueller[il] = m
        if out_s is not None:
            out_s[il] = m @ s_in
    return mueller, out_s


def mueller_bytes(n_values: float, *, stokes: bool = False, keep_mueller: bool = True) -> float:
    """Bytes of the polarimetric variables for ``n_values`` (wavelength x direction) values:
    128 per value for ``mueller`` (16 float64), 32 for ``brdf_stokes``."""
    return float(n_values) * ((128.0 if keep_mueller else 0.0) + (32.0 if stokes else 0.0))


def treatment_of(ds: Any) -> str:
    """The Mueller treatment a lobe Dataset was made with (from its attributes).

    ``model="paper"`` -> ``"paper"``; the geometric route (``model="facet"``) -> ``"kirchhoff"``
    (Fresnel at the specular facet, the same Jones matrix); otherwise the ``polarization_treatment``
    attribute when there is one, else ``"church"``.
    """
    model = str(ds.attrs.get("model", "rr"))
    if model == "paper":
        return "paper"
    if model == "facet" or ds.attrs.get("route") == "geometric":
        return "kirchhoff"
    return str(ds.attrs.get("polarization_treatment", ds.attrs.get("polarization", "church")))


def add_polarimetric(ds: Any, *, polarimetric: bool = True, stokes: Sequence[float] | None = None,
                     kirchhoff_share: Any = None) -> Any:
    """Add ``mueller`` (and, with ``stokes``, ``brdf_stokes``) to a lobe Dataset.

    Parameters
    ----------
    ds : xarray.Dataset
        A lobe from :func:`scatterkit.brdf` (either route; gridded or at explicit directions):
        ``brdf``, ``n``, ``kappa``, the ``theta_i_rad`` and ``phi_i_rad`` attributes.
    polarimetric : bool
        Add ``mueller`` (``wavelength``, ``v``, ``u``, ``row``, ``col``), 1/sr.
    stokes : (4,) sequence of float, optional
        Also add ``brdf_stokes`` (``wavelength``, ``v``, ``u``, ``stokes``) for this incident
        Stokes vector (normalised to S0 = 1).
    kirchhoff_share : array_like, optional
        See :func:`lobe_mueller` (shape of ``brdf``); default: the lobe's own
        ``kirchhoff_share`` variable where it has one (a lobe made with a mixed treatment).

    Returns
    -------
    xarray.Dataset
        The same lobe with the new variables and coordinates ``row``, ``col`` (0..3) and
        ``stokes`` (``S0``..``S3``); attributes ``polarimetric_treatment`` and, with ``stokes``,
        ``incident_stokes``.
    """
    if not polarimetric and stokes is None:
        return ds
    t0 = time.perf_counter()
    treatment = treatment_of(ds)
    if kirchhoff_share is None and "kirchhoff_share" in ds and treatment not in MUELLER_FACTORS:
        kirchhoff_share = ds["kirchhoff_share"].values  # a mixed treatment's own split
    share = None if kirchhoff_share is None else np.asarray(kirchhoff_share, dtype=float)
    if share is None and treatment not in MUELLER_FACTORS:
        raise ScatterkitValueError(
            f"polarimetric output of a lobe made with the {treatment!r} treatment needs the "
            "share of each value carried by the tangent-plane term (kirchhoff_share), which "
            "this lobe does not hold")
    brdf = ds["brdf"]
    dims = brdf.dims
    values = np.asarray(brdf.values, dtype=float)
    n_wl = values.shape[0]
    flat = values.reshape(n_wl, -1)
    if "direction" in dims:
        ex, ey = ds["u"].values, ds["v"].values
    else:
        uu, vv = np.meshgrid(ds["u"].values, ds["v"].values)
        ex, ey = uu.ravel(), vv.ravel()
    index = np.asarray(ds["n"].values, dtype=float) + 1j * np.asarray(ds["kappa"].values,
                                                                       dtype=float)
    mueller, bstokes = lobe_mueller(
        flat, theta_i_rad=float(ds.attrs["theta_i_rad"]),
        phi_i_rad=float(ds.attrs.get("phi_i_rad", 0.0)), ex=ex, ey=ey, eps=index**2,
        treatment=treatment, stokes=stokes, keep_mueller=polarimetric,
        kirchhoff_share=None if share is None else share.reshape(n_wl, -1))
    ds = ds.assign_coords(row=("row", np.arange(4)), col=("col", np.arange(4)))
    attrs = {**MUELLER_ATTRS, "treatment": treatment if share is None else "church+kirchhoff"}
    if mueller is not None:
        ds["mueller"] = ((*dims, "row", "col"), mueller.reshape(*values.shape, 4, 4), attrs)
    if bstokes is not None:
        s_in = check_stokes(stokes)
        ds = ds.assign_coords(stokes=("stokes", ["S0", "S1", "S2", "S3"]))
        ds["brdf_stokes"] = ((*dims, "stokes"), bstokes.reshape(*values.shape, 4), {
            "units": "1/sr", "long_name": "scattered Stokes BRDF for the incident Stokes vector "
                                          "incident_stokes (per unit incident irradiance)",
            "incident_stokes": s_in.tolist(), "stokes_convention": STOKES_CONVENTION,
            "frames": SP_FRAMES})
        ds.attrs["incident_stokes"] = s_in.tolist()
    ds.attrs["polarimetric_treatment"] = attrs["treatment"]
    ds.attrs["stokes_convention"] = STOKES_CONVENTION
    seconds = time.perf_counter() - t0
    ds.attrs["polarimetric_runtime_s"] = seconds
    ds.attrs["runtime_s"] = float(ds.attrs.get("runtime_s", 0.0)) + seconds
    return ds


def realisability_defect(mueller: Any) -> dict[str, float]:
    """How far Mueller matrices are from those of deterministic (non-depolarising) Jones
    matrices, which the first-order and facet factors are.

    Returns the largest, over the matrices, of: :math:`\\max_j|M_{0j}|-M_{00}` and
    :math:`\\max_i|M_{i0}|-M_{00}` (relative to :math:`M_{00}`; <= 0 when realisable), the
    largest degree of polarisation of the light scattered from a fully polarised beam
    (<= 1; 1 for a deterministic matrix), and :math:`|\\mathrm{tr}(M^TM)-4M_{00}^2|/M_{00}^2`
    (0 for a deterministic matrix). NaN matrices and zero ones are skipped.
    """
    m = np.asarray(mueller, dtype=float).reshape(-1, 4, 4)
    m00 = m[:, 0, 0]
    ok = np.isfinite(m00) & (m00 > 0) & np.all(np.isfinite(m), axis=(1, 2))
    m, m00 = m[ok], m00[ok]
    if not m.size:
        return {"row_excess": math.nan, "column_excess": math.nan, "max_dop": math.nan,
                "trace_defect": math.nan}
    row = (np.abs(m[:, 0, 1:]).max(axis=1) - m00) / m00
    col = (np.abs(m[:, 1:, 0]).max(axis=1) - m00) / m00
    # fully polarised probes: +-S1, +-S2, +-S3 and a few oblique ones
    probes = np.array([[1, 1, 0, 0], [1, -1, 0, 0], [1, 0, 1, 0], [1, 0, -1, 0], [1, 0, 0, 1],
                       [1, 0, 0, -1], [1, 0.6, 0.48, 0.64], [1, -0.36, 0.8, -0.48]], float)
    out = np.einsum("nij,pj->npi", m, probes)
    lit = out[..., 0] > 1e-9 * m00[:, None]  # a probe the matrix does not extinguish
    dop = np.where(lit, np.sqrt(np.sum(out[..., 1:] ** 2, axis=-1))
                   / np.where(lit, out[..., 0], 1.0), 0.0)
    trace = np.abs(np.einsum("nij,nij->n", m, m) - 4 * m00**2) / m00**2
    return {"row_excess": float(row.max()), "column_excess": float(col.max()),
            "max_dop": float(dop.max()), "trace_defect": float(trace.max())}


def polarimetric_summary(ds: Any) -> list[str]:
    """Lines for the printed summary of a lobe with polarimetric output."""
    lines = []
    if "mueller" in ds:
        m = ds["mueller"]
        wl = ds["wavelength"].values
        mid = int(np.argmin(np.abs(wl - 550e-9)))
        vals = np.asarray(m.isel(wavelength=mid).values).reshape(-1, 4, 4)
        ok = np.isfinite(vals[:, 0, 0]) & (vals[:, 0, 0] > 0)
        dop = (np.sqrt(np.sum(vals[ok, 1:, 0] ** 2, axis=-1)) / vals[ok, 0, 0]
               if ok.any() else np.array([np.nan]))
        treatment = ds.attrs.get("polarimetric_treatment", "")
        lines.append(
            f"polarimetric: mueller {tuple(m.shape)} (1/sr, {treatment} treatment, "
            f"SCATMECH Stokes convention, s/p frames of physics.md 1.4); "
            f"m00 = brdf; degree of polarisation of scattered natural light at "
            f"{wl[mid] * 1e9:.0f} nm: median {float(np.median(dop)):.3g}, max "
            f"{float(np.max(dop)):.3g}")
    if "brdf_stokes" in ds:
        s_in = ds.attrs.get("incident_stokes", [])
        lines.append(f"brdf_stokes: scattered Stokes BRDF for the incident Stokes vector "
                     f"{', '.join(f'{x:.4g}' for x in s_in)} (1/sr)")
    return lines
