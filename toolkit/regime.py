"""Expected model error of the phase-screen method, from the regime map against the exact solver.

``toolkit/data/regime_map.csv`` (package data, written by ``benchmarks/regime_map.py``) holds the
measured error of the flatland method against the boundary-integral solution of Maxwell's
equations (:mod:`scatterkit.rigorous`) for Gaussian profiles, speckle-averaged, over
:math:`\\sigma/\\lambda` 0.01-1, :math:`\\ell/\\lambda` 0.5-20 and :math:`\\theta_i` 0-85 deg, for a
perfect conductor (and an aluminium subset), s and p, each treatment of
:mod:`scatterkit.treatment`. ``model_error`` is the largest of the albedo error and the errors of
the energy in 15-degree bins (those holding more than 1 % of the incident or of the diffuse
power, centred on the specular direction; bins whose speckle noise exceeds 5 % are left out and
bin errors count beyond twice their standard error).
See ``docs/regime-map.md``.

:func:`expected_model_error` interpolates it (linearly in :math:`\\log\\sigma`,
:math:`\\log\\ell` and :math:`\\theta_i`) so that a lobe can report the error expected in its
regime and warn outside the validated region.
"""

from __future__ import annotations

import csv
import functools
import math
from dataclasses import dataclass
from importlib import resources
from typing import Any

import numpy as np

from .errors import ScatterkitValueError, ScatterkitWarning

__all__ = [
    "CLASSES",
    "ENERGY_TOLERANCE",
    "PEC_EPS",
    "RegimeEstimate",
    "RegimeWarning",
    "energy_attrs",
    "energy_normalisation",
    "energy_summary",
    "energy_variables",
    "expected_model_error",
    "facet_reflectance",
    "lobe_regime",
    "lobe_regime_checked",
    "regime_summary",
    "regime_table",
]

#: Classes of the map: within 5 %, within 20 %, fails.
CLASSES = ("within 5 %", "within 20 %", "fails")


@dataclass(frozen=True)
class RegimeEstimate:
    """Expected error of the method at a point of the regime map.

    Attributes
    ----------
    model_error : float
        Interpolated model error (fraction; 0.05 is 5 %).
    energy_error : float
        Interpolated albedo error, fraction.
    klass : str
        One of :data:`CLASSES` for ``model_error``.
    inside : bool
        Whether the point lies inside the measured grid (otherwise the nearest edge values are
        used and the estimate is an extrapolation).
    rms_slope : float
        :math:`\\sqrt2\\sigma/\\ell` of the Gaussian profile with these parameters.
    """

    model_error: float
    energy_error: float
    klass: str
    inside: bool
    rms_slope: float


@functools.cache
def regime_table() -> tuple[dict[str, str], ...]:
    """The rows of ``regime_map.csv`` (strings), read once."""
    text = resources.files("scatterkit").joinpath("data/regime_map.csv").read_text("utf-8")
    lines = [ln for ln in text.splitlines() if ln and not ln.startswith("#")]
    return tuple(csv.DictReader(lines))


def _klass(err: float) -> str:
    return CLASSES[0] if err <= 0.05 else (CLASSES[1] if err <= 0.20 else CLASSES[2])


@functools.cache
def _grid(material: str, treatment: str, state: str):
    rows = [r for r in regime_table() if r["material"] == material
            and r["treatment"] == treatment and (state == "natural" or r["state"] == state)]
    if not rows:
        raise ScatterkitValueError(
            f"the regime map has no rows for material {material!r}, treatment {treatment!r}, "
            f"state {state!r}")
    sig = sorted({float(r["sigma_over_lambda"]) for r in rows})
    ell = sorted({float(r["ell_over_lambda"]) for r in rows})
    th = sorted({float(r["theta_i_deg"]) for r in rows})
    err = np.full((len(sig), len(ell), len(th)), np.nan)
    en = np.full_like(err, np.nan)
    for r in rows:  # natural: the worse of s and p
        i, j = sig.index(float(r["sigma_over_lambda"])), ell.index(float(r["ell_over_lambda"]))
        t = th.index(float(r["theta_i_deg"]))
        err[i, j, t] = np.fmax(err[i, j, t], float(r["model_error"]))
        en[i, j, t] = np.fmax(en[i, j, t], abs(float(r["energy_ratio"]) - 1.0))
    return np.log(sig), np.log(ell), np.asarray(th), err, en


def _interp(axes, values, point):
    """Multilinear interpolation on a regular (possibly non-uniform) grid, clamped to it."""
    idx, wts = [], []
    for ax, p in zip(axes, point, strict=True):
        p = min(max(p, ax[0]), ax[-1])
        j = int(np.clip(np.searchsorted(ax, p) - 1, 0, max(len(ax) - 2, 0)))
        if len(ax) == 1:
            idx.append((0, 0))
            wts.append(0.0)
            continue
        idx.append((j, j + 1))
        wts.append((p - ax[j]) / (ax[j + 1] - ax[j]))
    total, norm = 0.0, 0.0
    for corner in range(2 ** len(axes)):
        w, sel = 1.0, []
        for d in range(len(axes)):
            bit = (corner >> d) & 1
            sel.append(idx[d][bit])
            w *= wts[d] if bit else 1.0 - wts[d]
        v = values[tuple(sel)]
        if w > 0 and np.isfinite(v):
            total += w * v
            norm += w
    return total / norm if norm > 0 else math.nan


def expected_model_error(sigma_over_lambda: float, l_over_lambda: float,
                         theta_i_deg: float, *, treatment: str = "auto",
                         state: str = "natural", material: str = "pec") -> RegimeEstimate:
    """Model error of the method expected from the regime map.

    Parameters
    ----------
    sigma_over_lambda : float
        Rms height over wavelength (> 0).
    l_over_lambda : float
        Correlation length over wavelength (> 0; Gaussian autocovariance).
    theta_i_deg : float
        Incidence angle, degrees, in [0, 90).
    treatment : {"auto", "church", "kirchhoff"}
        Polarisation treatment of the method.
    state : {"s", "p", "natural"}
        Polarisation (natural: the worse of s and p).
    material : {"pec", "al"}
        Perfect conductor (the full map) or aluminium (a subset).

    Returns
    -------
    RegimeEstimate

    Examples
    --------
    >>> est = expected_model_error(0.01, 2.0, 30.0)
    >>> est.klass, est.inside
    ('within 5 %', True)
    """
    if not (sigma_over_lambda > 0 and l_over_lambda > 0 and 0 <= theta_i_deg < 90):
        raise ScatterkitValueError(
            "expected_model_error needs sigma/lambda > 0, l/lambda > 0 and theta_i in [0, 90) "
            f"degrees; got {sigma_over_lambda!r}, {l_over_lambda!r}, {theta_i_deg!r}")
    ls, ll, th, err, en = _grid(material, treatment, state)
    point = (math.log(sigma_over_lambda), math.log(l_over_lambda), float(theta_i_deg))
    inside = all(ax[0] - 1e-12 <= p <= ax[-1] + 1e-12
                 for ax, p in zip((ls, ll, th), point, strict=True))
    e = _interp((ls, ll, th), err, point)
    return RegimeEstimate(model_error=float(e),
                          energy_error=float(_interp((ls, ll, th), en, point)),
                          klass=_klass(e), inside=bool(inside),
                          rms_slope=math.sqrt(2.0) * sigma_over_lambda / l_over_lambda)


# -- diagnostics of a 2-D lobe ------------------------------------------------------------------
#: Far-field criterion: the wavefront-curvature phase at the patch edge, pi a^2/(lambda s), is
#: negligible below pi/8 rad (the classical Fraunhofer distance 2 D^2 / lambda).
FAR_FIELD_PHASE_RAD = math.pi / 8.0
#: The curvature spreads the incidence direction over the patch by a/s; below this fraction of
#: the source's own angular radius rho/s it widens the lobe's angular blur by under 0.5 %.
CURVATURE_BLUR_FRACTION = 0.1
#: Attributes written by :func:`lobe_regime` (all prefixed ``regime_``).
REGIME_SOURCE = ("regime map (docs/regime-map.md): flatland method with Church's factor against "
                 "the exact boundary-integral solver, perfect conductor, Gaussian profiles, "
                 "worst of s and p")


#: Largest side (samples) of the map whose autocorrelation gives the correlation length: the
#: ACF is an FFT of twice the size, (2 * 512)^2 complex values = 16 MB.
ACF_MAX_SIDE = 512


def _correlation_length(flat: Any, spatial_parameters: Any) -> float:
    """1/e length of the ACF (m) of a levelled map, on its central ACF_MAX_SIDE^2 crop; where
    the crop holds fewer than 8 such lengths, on the whole map averaged down in blocks."""
    import warnings as _w

    from .heightmap import HeightMap

    h = flat.heights_m
    rows, cols = h.shape

    def sal(hm):
        with _w.catch_warnings():
            _w.simplefilter("ignore")
            return float(spatial_parameters(hm, s=math.exp(-1.0), n_directions=36)["Sal"])

    r0, c0 = max(0, (rows - ACF_MAX_SIDE) // 2), max(0, (cols - ACF_MAX_SIDE) // 2)
    crop = h[r0:r0 + ACF_MAX_SIDE, c0:c0 + ACF_MAX_SIDE]
    ell = sal(HeightMap(crop, flat.pitch_x_m, flat.pitch_y_m))
    extent = min(crop.shape[0] * flat.pitch_y_m, crop.shape[1] * flat.pitch_x_m)
    # fewer than ~8 correlation lengths in the crop bias the estimate low (its mean and plane)
    if max(rows, cols) <= ACF_MAX_SIDE or (math.isfinite(ell) and ell < extent / 8):
        return ell
    b = math.ceil(max(rows, cols) / ACF_MAX_SIDE)  # block mean (NaN-aware)
    rr, cc = rows // b * b, cols // b * b
    blocks = h[:rr, :cc].reshape(rr // b, b, cc // b, b)
    with _w.catch_warnings():
        _w.simplefilter("ignore")
        coarse = np.nanmean(blocks, axis=(1, 3))
    return sal(HeightMap(coarse, flat.pitch_x_m * b, flat.pitch_y_m * b))


def lobe_regime(surface: Any, theta_i_rad: float, wavelengths_m: Any, *, height_rms_m: float,
                source_radius_m: float, source_distance_m: float,
                treatment: str = "church", curvature_applied: bool | None = None,
                ) -> tuple[dict[str, Any], list[str]]:
    """Where a 2-D lobe lies in the regime map, as Dataset attributes and warnings.

    Parameters
    ----------
    surface : HeightMap
        The patch (heights in m); its plane is removed before the correlation length
        (the 1/e decay of the autocorrelation, :func:`scatterkit.roughness.spatial_parameters`
        with ``s = 1/e``: the :math:`\\ell` of a Gaussian :math:`\\sigma^2e^{-\\tau^2/\\ell^2}`;
        on the central :data:`ACF_MAX_SIDE` square samples, or on the block-averaged map
        where that crop holds fewer than 8 correlation lengths)
        and the rms slope (:func:`scatterkit.roughness.sdq`, at the map's pitch) are measured.
    theta_i_rad : float
        Incidence angle, rad.
    wavelengths_m : array_like of float
        The lobe's wavelengths, m.
    height_rms_m : float
        The rms height the engine uses (window-weighted), m.
    source_radius_m, source_distance_m : float
        Source radius and distance, m (for the far-field check).
    treatment : {"church", "auto", "kirchhoff"}
        Polarisation treatment of the lobe (the regime map's rows of that treatment).
    curvature_applied : bool, optional
        Whether the lobe carries the wavefront-curvature phase (:mod:`scatterkit.curvature`);
        the far-field warning says so (None: not known, the far-field model assumed).

    Returns
    -------
    attrs : dict
        ``regime_sigma_over_lambda``, ``regime_ell_over_lambda`` (at the shortest and longest
        wavelengths: the extremes), ``regime_correlation_length_m``, ``regime_rms_slope``
        (Sdq, the rms gradient at the map's pitch: :math:`2\\sigma/\\ell` for an isotropic
        Gaussian surface), ``regime_rms_slope_gaussian`` (:math:`\\sqrt2\\sigma/\\ell`, the
        slope per axis of the Gaussian-equivalent profile, the regime map's rms slope),
        ``regime_rayleigh_parameter`` (:math:`4\\pi\\sigma\\cos\\theta_i/\\lambda` at the shortest
        wavelength; the reflected phase's rms, smooth when << 1), ``regime_fresnel_number``
        (:math:`a^2/(\\lambda s)`, :math:`a` half the larger patch side, shortest wavelength),
        ``regime_curvature_phase_rad`` (:math:`\\pi a^2/(\\lambda s)`, neglected by the
        far-field model), ``regime_curvature_blur_ratio`` (:math:`a/\\rho`: the spread of
        incidence directions over the patch relative to the source's angular radius),
        ``regime_expected_error`` (largest over the band, fraction), ``regime_class``,
        ``regime_inside_map`` (1 or 0), ``regime_warnings`` (count), ``regime_reference``.
    warnings : list of str
        One line per condition outside the validated region.
    """

    from .heightmap import level
    from .roughness import sdq, spatial_parameters

    wl = np.atleast_1d(np.asarray(wavelengths_m, dtype=np.float64))
    notes: list[str] = []
    try:
        flat = level(surface, degree=1)
        slope = float(sdq(flat))
        ell = _correlation_length(flat, spatial_parameters)
    except ScatterkitValueError as exc:  # too small or too sparse a map
        ell, slope = math.nan, math.nan
        notes.append(f"regime: the correlation length or slope could not be measured ({exc})")
    sigma = float(height_rms_m)
    ci = math.cos(theta_i_rad)
    lmin, lmax = float(wl.min()), float(wl.max())
    a = 0.5 * max(surface.size_m)
    fresnel = a * a / (lmin * source_distance_m)
    blur = a / source_radius_m
    attrs: dict[str, Any] = {
        "regime_sigma_over_lambda": [sigma / lmax, sigma / lmin],
        "regime_ell_over_lambda": [ell / lmax, ell / lmin],
        "regime_correlation_length_m": ell,
        "regime_rms_slope": slope,
        "regime_rms_slope_gaussian": math.sqrt(2.0) * sigma / ell if ell > 0 else math.nan,
        "regime_rayleigh_parameter": 4.0 * math.pi * sigma * ci / lmin,
        "regime_fresnel_number": fresnel,
        "regime_curvature_phase_rad": math.pi * fresnel,
        "regime_curvature_blur_ratio": blur,
        "regime_reference": REGIME_SOURCE,
    }
    err, inside = math.nan, False
    if sigma > 0 and ell > 0 and math.isfinite(ell):
        ests = [expected_model_error(sigma / lam, ell / lam, math.degrees(theta_i_rad),
                                     treatment=treatment) for lam in wl]
        err = max(e.model_error for e in ests)
        inside = all(e.inside for e in ests)
    attrs["regime_expected_error"] = err
    attrs["regime_class"] = _klass(err) if math.isfinite(err) else "unknown"
    attrs["regime_inside_map"] = int(inside)
    if not inside and math.isfinite(ell):
        notes.append(
            f"regime: sigma/lambda {sigma / lmax:.3g}-{sigma / lmin:.3g}, l/lambda "
            f"{ell / lmax:.3g}-{ell / lmin:.3g} lie outside the validated regime map "
            "(sigma/lambda 0.01-1, l/lambda 0.5-20): the expected error "
            f"{100 * err:.0f} % is an extrapolation from its edge")
    if math.isfinite(err) and err > 0.20:
        notes.append(
            f"regime: the model's expected error here is {100 * err:.0f} % (rms slope "
            f"{attrs['regime_rms_slope_gaussian']:.2f}, Rayleigh parameter "
            f"{attrs['regime_rayleigh_parameter']:.2f}, theta_i "
            f"{math.degrees(theta_i_rad):.0f} deg; docs/regime-map.md): "
            + ("Church's first-order factor is outside its validity" if treatment == "church"
               else f"the {treatment!r} polarisation treatment is outside its validity"))
    if math.pi * fresnel > FAR_FIELD_PHASE_RAD and blur > CURVATURE_BLUR_FRACTION:
        done = ("the lobe carries it (curvature applied, paraxial phase "
                "k|Omega' x r|^2/2s; scatterkit.curvature)" if curvature_applied else
                "the model neglects it (curvature not applied; curvature='on' applies it)")
        notes.append(
            f"regime: far field not reached: the wavefront-curvature phase at the patch edge is "
            f"{math.pi * fresnel:.2g} rad (Fresnel number {fresnel:.2g}) and spreads the "
            f"incidence over {a / source_distance_m:.2g} rad, {blur:.2g} of the source's "
            f"angular radius; {done}")
    attrs["regime_warnings"] = len(notes)
    return attrs, notes


def regime_summary(attrs: dict[str, Any]) -> list[str]:
    """Summary lines of the ``regime_*`` attributes of a lobe (empty if there are none)."""
    if "regime_expected_error" not in attrs:
        return []
    err = float(attrs["regime_expected_error"])
    sl = attrs["regime_sigma_over_lambda"]
    el = attrs["regime_ell_over_lambda"]
    return [
        f"regime: sigma/lambda {float(sl[0]):.3g}-{float(sl[1]):.3g}, l/lambda "
        f"{float(el[0]):.3g}-{float(el[1]):.3g}, rms slope {attrs['regime_rms_slope']:.3g} "
        f"(Gaussian-equivalent {attrs['regime_rms_slope_gaussian']:.3g}), Rayleigh parameter "
        f"{attrs['regime_rayleigh_parameter']:.3g}, Fresnel number "
        f"{attrs['regime_fresnel_number']:.3g}",
        f"regime: expected model error {100 * err:.0f} % ({attrs['regime_class']}"
        f"{'' if attrs['regime_inside_map'] else ', extrapolated'}); "
        f"{attrs['regime_warnings']} regime warning(s)",
    ]


# -- energy of a 2-D lobe (white furnace) -------------------------------------------------------
#: Permittivity of a perfect conductor for the factors of :mod:`scatterkit.polarization`.
PEC_EPS = complex(np.inf, 0.0)


class RegimeWarning(ScatterkitWarning):
    """The lobe lies where the model's physics is not validated (or its energy was corrected)."""


def facet_reflectance(omega_t: Any, ex: Any, ey: Any, eps: complex) -> np.ndarray:
    """Unpolarised Fresnel reflectance at the specular facet (half vector), dimensionless.

    ``omega_t`` is the tangential part of the unit vector towards the source (the map
    frame's :math:`\\sin\\theta_i(\\cos\\phi_i,\\sin\\phi_i)`), ``(ex, ey)`` the outgoing
    direction cosines; the facet's local incidence :math:`\\theta_d` has
    :math:`\\cos2\\theta_d=\\hat\\omega_i\\cdot\\hat\\omega_o`.

    Examples
    --------
    >>> import numpy as np
    >>> r = facet_reflectance(np.array([0.5, 0.0]), np.array([-0.5]), np.array([0.0]), -1e12)
    >>> bool(abs(r[0] - 1) < 1e-5)
    True
    """
    from .polarization import fresnel_reflectance

    ot = np.asarray(omega_t, dtype=np.float64)
    ex = np.asarray(ex, dtype=np.float64)
    ey = np.asarray(ey, dtype=np.float64)
    oz = math.sqrt(max(0.0, 1.0 - float(ot @ ot)))
    ez = np.sqrt(np.clip(1.0 - ex * ex - ey * ey, 0.0, None))
    cos2 = np.clip(ot[0] * ex + ot[1] * ey + oz * ez, -1.0, 1.0)
    return fresnel_reflectance(0.5 * np.arccos(cos2), eps)


#: White albedos within this of 1 are left as Eq. 44 gives them (reported in ``white_albedo``).
#: Two mechanisms give a white albedo above 1: the variation of C Qbar across the source image,
#: which the model freezes at the source centre (7e-4 for a flat mirror at alpha = 0.05,
#: physics.md 5.4(a); 1.3 % for a smooth Gaussian patch at 60 deg, alpha 0.08, 650 nm; the
#: frozen factors themselves were measured 0.93-1.085 of a sum over source points at alpha
#: 0.12, issue 15), and Church's factor beyond first order, far larger (1.18 on a 1 um patch
#: at normal incidence, 1.4-1.7 on rough aluminium at 75-80 deg). The white furnace is for the
#: second; below this bound the excess is read as the first and left (it is reported).
ENERGY_TOLERANCE = 0.05


def energy_normalisation(albedo: Any, white_albedo: Any, facet_albedo: Any) -> np.ndarray:
    """Factor dividing a lobe per wavelength (white furnace): 1 where Church's factor keeps
    the energy of a perfect conductor, else albedo over the tangent-plane energy.

    The white albedo :math:`A_w` is the albedo the same phase-screen lobe has with the factors
    of a perfect conductor, which reflects all it receives. Church's factor :math:`C\\bar Q`
    (first-order perturbation theory) exceeds that energy (:math:`A_w>1`) wherever the
    phase-screen spectrum reaches far from the specular direction: rough or steep surfaces,
    and patches so small that the window's diffraction spreads the specular lobe over the
    hemisphere. There the lobe keeps its shape and takes the energy of the tangent-plane
    (Kirchhoff) model: Fresnel's reflectance at each direction's facet, averaged over the
    conductor's lobe normalised to 1, :math:`A_F/A_w` (``facet_albedo`` :math:`A_F`); the
    factor is :math:`A/(A_F/A_w)`. A perfect conductor then has albedo 1, a flat mirror
    :math:`R(\\theta_i)`. Where :math:`A_w\\le1+` :data:`ENERGY_TOLERANCE` (light lost to
    directions the model does not carry, or an excess within the engine's accuracy target) or
    a value is NaN the factor is 1.

    Examples
    --------
    >>> energy_normalisation([0.9, 1.08, 0.5], [0.98, 1.2, float("nan")], [0.9, 1.08, 1.0]).tolist()
    [1.0, 1.2, 1.0]
    """
    a = np.asarray(albedo, dtype=np.float64)
    w = np.asarray(white_albedo, dtype=np.float64)
    f = np.asarray(facet_albedo, dtype=np.float64)
    ok = (np.isfinite(a) & np.isfinite(w) & np.isfinite(f) & (w > 1.0 + ENERGY_TOLERANCE)
          & (f > 0) & (a > 0))
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(ok, a * w / np.where(ok, f, 1.0), 1.0)


def energy_attrs(diagnostics: dict[str, Any], albedo: Any) -> dict[str, Any]:
    """Attributes of a lobe's white-furnace normalisation (:func:`energy_normalisation`)."""
    scale = np.asarray(diagnostics.get("energy_normalisation", np.ones(1)), dtype=np.float64)
    white = np.asarray(diagnostics.get("white_albedo", np.full(1, np.nan)), dtype=np.float64)
    a = np.asarray(albedo, dtype=np.float64)
    comp = diagnostics.get("energy_compensation")
    if comp is not None:  # issue 15: the treatments other than Church's
        comp = np.asarray(comp, dtype=np.float64)
        white = np.asarray(diagnostics.get("white_albedo", np.full(1, np.nan)), dtype=float)
        return {
            "energy_normalisation_method": (
                "energy compensation (the flatland engine's rule, scatterkit.treatment."
                "energy_compensation): the non-first-order part of each wavelength multiplied "
                "so that a perfect conductor keeps its energy (variables white_albedo, "
                "energy_compensation; docs/regime-map.md)"),
            "energy_normalised_wavelengths": int(np.sum(scale != 1.0)),
            "energy_normalisation_max": float(scale.max()) if scale.size else 1.0,
            "energy_compensation_clipped_wavelengths": int(np.sum(np.asarray(
                diagnostics.get("energy_compensation_clipped", False)))),
            "treatment_fallback_wavelengths": int(diagnostics.get(
                "treatment_fallback_wavelengths", 0)),
            "energy_compensation_min": float(comp.min()) if comp.size else 1.0,
            "energy_compensation_max": float(comp.max()) if comp.size else 1.0,
            "white_albedo_max": float(np.nanmax(white)) if np.isfinite(white).any()
            else math.nan,
            "albedo_above_one_count": int(np.sum(a > 1.0)),
        }
    return {
        "energy_normalisation_method": (
            "white furnace: each wavelength divided by the albedo of the same lobe for a "
            "perfect conductor where that exceeds 1 (variables white_albedo, "
            "energy_normalisation; docs/regime-map.md)"),
        "energy_normalised_wavelengths": int(np.sum(scale != 1.0)),
        "energy_normalisation_max": float(scale.max()) if scale.size else 1.0,
        "white_albedo_max": float(np.nanmax(white)) if np.isfinite(white).any() else math.nan,
        "albedo_above_one_count": int(np.sum(a > 1.0)),
    }


def energy_variables(diagnostics: dict[str, Any]) -> dict[str, Any]:
    """``white_albedo`` and ``energy_normalisation`` (wavelength) for the lobe Dataset."""
    out = {}
    if "white_albedo" in diagnostics:
        out["white_albedo"] = ("wavelength", np.asarray(diagnostics["white_albedo"], dtype=float),
                               {"units": "1", "long_name": "albedo of the same lobe for a "
                                "perfect conductor (before normalisation)"})
    if "energy_normalisation" in diagnostics:
        out["energy_normalisation"] = (
            "wavelength", np.asarray(diagnostics["energy_normalisation"], dtype=float),
            {"units": "1", "long_name": "factor the lobe was divided by (1: none)"})
    if "energy_compensation" in diagnostics or "energy_normalisation" in diagnostics:
        # every lobe has it (the same variables for every treatment and route): 1 where the
        # treatment has no compensation (Church's, the geometric route)
        comp = diagnostics.get("energy_compensation")
        if comp is None:
            comp = np.ones(np.asarray(diagnostics["energy_normalisation"]).shape)
        out["energy_compensation"] = (
            "wavelength", np.asarray(comp, dtype=float),
            {"units": "1", "long_name": "factor on the non-first-order part of the lobe "
             "(energy compensation; 1: none)"})
    return out


def energy_summary(attrs: dict[str, Any]) -> list[str]:
    """Summary line of the white-furnace normalisation (empty if there is none)."""
    n = int(attrs.get("energy_normalised_wavelengths", 0))
    lines = []
    if n:
        lines.append(
            f"energy: Church's factor gave a perfect conductor more energy than it receives "
            f"(white albedo up to {attrs['white_albedo_max']:.4f}); the lobe takes the "
            f"tangent-plane energy at {n} wavelength(s), divided by up to "
            f"{attrs['energy_normalisation_max']:.4f} (variables white_albedo, "
            "energy_normalisation)")
    if "energy_compensation_min" in attrs:
        lines.append(
            f"energy: compensation of the non-first-order part x"
            f"{attrs['energy_compensation_min']:.4f}..{attrs['energy_compensation_max']:.4f} "
            f"(white albedo before it up to {attrs['white_albedo_max']:.4f}; variable "
            "energy_compensation)"
            + (f"; at its bound at {attrs['energy_compensation_clipped_wavelengths']} "
               "wavelength(s)" if attrs.get("energy_compensation_clipped_wavelengths") else "")
            + (f", which took the tangent-plane treatment instead "
               f"({attrs['treatment_fallback_wavelengths']})"
               if attrs.get("treatment_fallback_wavelengths") else ""))
        if n:
            lines[0] = (f"energy: the perfect conductor's lobe still exceeded 1 after the "
                        f"compensation; divided by up to {attrs['energy_normalisation_max']:.4f}"
                        f" at {n} wavelength(s) (variable energy_normalisation)")
    if int(attrs.get("albedo_above_one_count", 0)):
        lines.append(f"energy: albedo above 1 at {attrs['albedo_above_one_count']} "
                     "wavelength(s)")
    return lines


def lobe_regime_checked(surface: Any, theta_i_rad: float, wavelengths_m: Any, lobe: Any, *,
                        height_rms_m: float, source: Any,
                        curvature_applied: bool | None = None,
                        treatment: str = "church") -> dict[str, Any]:
    """:func:`lobe_regime` for a lobe of :func:`scatterkit.lobe.evaluate`, with its warnings
    (:class:`RegimeWarning`) issued, one per condition, and one where the albedo still
    exceeds 1 or the energy was normalised."""
    import warnings

    attrs, notes = lobe_regime(surface, theta_i_rad, wavelengths_m, height_rms_m=height_rms_m,
                               source_radius_m=float(source.radius_m),
                               source_distance_m=float(source.distance_m),
                               curvature_applied=curvature_applied, treatment=treatment)
    scale = np.asarray(lobe.diagnostics.get("energy_normalisation", np.ones(1)), dtype=float)
    white = np.asarray(lobe.diagnostics.get("white_albedo", np.ones(1)), dtype=float)
    clipped = int(np.sum(np.asarray(lobe.diagnostics.get("energy_compensation_clipped",
                                                          False))))
    fallback = int(lobe.diagnostics.get("treatment_fallback_wavelengths", 0))
    if clipped:
        notes.append(
            f"energy: the energy compensation of the non-first-order part reached its bound at "
            f"{clipped} wavelength(s): the first-order part (Church's factor) carries most of "
            "the energy (rough surface near grazing incidence); "
            + (f"the tangent-plane treatment (polarization='kirchhoff') was used at those "
               f"{fallback} wavelength(s) instead (treatment_fallback_wavelengths; "
               "docs/regime-map.md)" if fallback else
               "the albedo is uncertain there (docs/regime-map.md)"))
    if np.any(scale != 1.0):
        notes.append(
            f"energy: Church's first-order factor gave a perfect conductor up to "
            f"{np.nanmax(white):.4f} times the energy it receives; the lobe was given the "
            f"tangent-plane energy (divided by up to {scale.max():.4f}) at "
            f"{int(np.sum(scale != 1.0))} wavelength(s) (white furnace)")
    above = int(np.sum(np.asarray(lobe.albedo, dtype=float) > 1.0))
    if above:
        notes.append(f"energy: the albedo exceeds 1 at {above} wavelength(s)")
    for note in notes:
        warnings.warn(note, RegimeWarning, stacklevel=3)
    attrs["regime_warnings"] = len(notes)
    return attrs
