"""Flatland (x–z plane) validation: the 1-D coherence method and an elementary-radiator truth.

Implements the validation of Steinberg & Yan 2021, "A Generic Framework for Physical Light
Transport", ACM TOG 40(4), Sec. 8.2 and Fig. 7: a surface profile :math:`h(x)` lit by a natural
source made of independent elementary radiators. Two routes give the same BRDF:

* the **method** (:func:`flatland_brdf`), the 1-D analogue of Eqs. 42–44 (physics reference
  Secs. 3–5): frequency response of the windowed phase screen, smoothed by the angular kernel
  of the source, times the s-polarised Church factor (App. D);
* the **ground truth** (:func:`ground_truth_brdf`), which has no coherence formalism at all:
  every radiator of a source disk is a 2-D point source whose exact cylindrical wave is
  scattered coherently by the profile (Kirchhoff phase integral with the Church factor at the
  radiator's own incidence angle); intensities are added over radiators, then over wavelengths.

Geometry (flatland restriction of the 3-D conventions): the source centre lies at distance
:math:`s` in direction :math:`(\\sin\\theta_i, \\cos\\theta_i)` (on the +x side); outgoing
directions are :math:`(\\sin\\theta_o, \\cos\\theta_o)` with signed :math:`\\theta_o`, so the
specular direction is :math:`\\theta_o=-\\theta_i`. The source is a disk of radius
:math:`\\rho` in the x–z plane (the cross-section of a uniformly emitting cylinder); its
brightness seen from the patch is proportional to the chord length, a semicircle, whose Fourier
transform gives the degree of coherence :math:`2J_1(v)/v`,
:math:`v = k\\rho\\cos\\theta_i|d|/s`.

Normalisation (1-D, derived in :func:`flatland_brdf`): the BRDF is per radian of outgoing angle
and a flat mirror gives :math:`\\int f\\cos\\theta_o\\,d\\theta_o = |r_s|^2`.

Beyond the paper, two options correct the far-field idealisations of the method (physics
reference Sec. 9.5): ``source_mapping="exact"`` maps each source direction to its exact
tangential frequency :math:`k(\\sin(\\theta_i+\\delta)-\\sin\\theta_i)` with the exact chord
weight, and ``curvature=True`` multiplies the transmission function by the incident wavefront
curvature :math:`e^{ik x^2\\cos^2\\theta_i/2s}`.
"""

from __future__ import annotations

from ..treatment import POLARIZATION_STATES
from .datasets import (
    BUILTIN_PROFILES,
    BuiltinProfile,
    agreement,
    broadband_curves,
    builtin_profile,
    flatland_dataset,
    summary_lines,
    validation_dataset,
)
from .inputs import POLARIZATIONS, SOURCE_MAPPINGS, angle_grid, parse_wavelengths
from .method import (
    FLATLAND_METHODS,
    METHODS,
    coherent_brdf,
    flat_mirror_peak,
    flatland_brdf,
    s_polarised_factor,
    source_coherence,
)
from .truth import ground_truth_brdf, radiator_positions

__all__ = [
    "BUILTIN_PROFILES",
    "FLATLAND_METHODS",
    "METHODS",
    "POLARIZATIONS",
    "POLARIZATION_STATES",
    "SOURCE_MAPPINGS",
    "BuiltinProfile",
    "agreement",
    "angle_grid",
    "broadband_curves",
    "builtin_profile",
    "coherent_brdf",
    "flat_mirror_peak",
    "flatland_brdf",
    "flatland_dataset",
    "ground_truth_brdf",
    "parse_wavelengths",
    "radiator_positions",
    "s_polarised_factor",
    "source_coherence",
    "summary_lines",
    "validation_dataset",
]
