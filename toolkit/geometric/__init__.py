"""Geometric-optics BRDF of a measured surface: the facet limit of Eq. 42.

When the pixel pitch is far above the wavelength, the map cannot sample the phase of the
reflected field and the wave route (:mod:`scatterkit.lobe`, Eqs. 42-44) cannot run; on a rough
surface it also has nothing to add, because the structure that diffracts light is below what
the map records. (A smooth surface whose only obstacle is a few unsampleable steps keeps the
wave route with those points masked; :func:`route`.)
The physics that applies is then geometric optics (the Kirchhoff tangent-plane limit evaluated
by stationary phase; docs/physics.md, "The geometric route"): every facet of the measured map
is a small mirror, and the BRDF is the microfacet form

.. math::

    f(\\Omega', \\hat e, \\lambda) = \\frac{F(\\theta_d, \\lambda)\\,D(\\hat m)\\,
    G_2(\\Omega', \\hat e)}{4\\cos\\theta_i\\cos\\theta_o},\\qquad
    D(\\hat m) = \\frac{p(\\mathbf s)}{m_z^4},\\qquad
    \\hat m = \\frac{\\Omega' + \\hat e}{|\\Omega' + \\hat e|},\\qquad
    \\mathbf s = -\\frac{\\hat m_\\perp}{m_z}

(1/sr), with :math:`p` the density of the measured slopes :math:`\\mathbf s = \\nabla h` (per
unit projected area, weighted by the illuminated footprint :math:`w^2`), :math:`F` the Fresnel
reflectance for natural light at the facet (:math:`\\cos\\theta_d = \\Omega'\\cdot\\hat m`) and
:math:`G_2 = 1/(1+\\Lambda(\\Omega')+\\Lambda(\\hat e))` the height-correlated Smith
shadowing-masking function, with Smith's :math:`\\Lambda` computed from the measured slopes
themselves,

.. math::

    \\Lambda(\\hat\\omega) = \\frac{\\langle (q - \\mu)^+ \\rangle}{\\mu},\\qquad
    q = \\mathbf s\\cdot\\hat\\omega_\\perp/|\\hat\\omega_\\perp|,\\ \\mu = \\cot\\theta_\\omega .

For Gaussian slopes :math:`p` and :math:`\\Lambda` are Beckmann's (:func:`beckmann_brdf` gives
the closed form the tests compare with). Energy is computed independently of the gridded lobe,
from the facets themselves (:func:`facet_albedo`):

.. math::

    a(\\lambda) = \\Big\\langle F\\,G_2\\,\\Big(1 - \\frac{\\mathbf s\\cdot\\Omega'_\\perp}
    {\\cos\\theta_i}\\Big)^+ \\Big\\rangle_{\\text{mirror direction above the horizon}},

which tends to :math:`F(\\theta_i)` for small slopes.

Limits (stated in every result's ``route_limits`` attribute; figures in docs/physics.md):
single scattering only (light masked by the surface is lost, the loss is counted as
``masking_loss``), no diffraction, speckle or coherence of the source (its size enters only
as the blur of the lobe by its image, :func:`gridded_brdf`), structure finer than the pitch is
absent, and the coherent specular part that a smooth surface keeps (estimated as
:math:`F(\\theta_i)|\\langle e^{-i\\gamma h}\\rangle|^2` and reported as ``albedo_specular``) is
spread into the facet lobe instead of forming a peak.

References
----------
Beckmann, P. and Spizzichino, A. (1963). The Scattering of Electromagnetic Waves from Rough
Surfaces. Cook, R. L. and Torrance, K. E. (1982). A reflectance model for computer graphics.
ACM TOG 1(1). Smith, B. G. (1967). Geometrical shadowing of a random rough surface. IEEE TAP
15(5). Heitz, E. (2014). Understanding the masking-shadowing function in microfacet-based BRDFs.
JCGT 3(2). Steinberg, S. and Yan, L.-Q. (2021), Sec. 8.1 (the wave route this one replaces).
"""

from __future__ import annotations

from .dataset import brdf
from .facets import (
    FINE_GRID_MAX,
    FacetEnergy,
    beckmann_brdf,
    beckmann_lambda,
    facet_albedo,
    facet_brdf,
    gridded_brdf,
)
from .limits import (
    ALBEDO_CHUNK,
    COHERENT_FRACTION_LIMIT,
    GEOMETRIC_UPSAMPLING_MIN,
    KDE_MAX_CELLS,
    LAMBDA_AZIMUTHS,
    LAMBDA_BINS,
    LAMBDA_MAX_SAMPLES,
    LAMBDA_POLAR,
    QUANTILE_MAX_SAMPLES,
    ROUTE_LIMITS,
    SOURCE_BLUR_LIMIT,
    STEP_MASK_FRACTION,
    WAVE_FFT_BYTES_LIMIT,
)
from .routing import heavy_upsampling, masked_steps_plan, rough_and_upsampled, route, route_summary
from .slopes import SlopeDistribution, facet_slopes, slope_distribution

__all__ = [
    "ALBEDO_CHUNK",
    "COHERENT_FRACTION_LIMIT",
    "FINE_GRID_MAX",
    "GEOMETRIC_UPSAMPLING_MIN",
    "KDE_MAX_CELLS",
    "LAMBDA_AZIMUTHS",
    "LAMBDA_BINS",
    "LAMBDA_MAX_SAMPLES",
    "LAMBDA_POLAR",
    "QUANTILE_MAX_SAMPLES",
    "ROUTE_LIMITS",
    "SOURCE_BLUR_LIMIT",
    "STEP_MASK_FRACTION",
    "WAVE_FFT_BYTES_LIMIT",
    "FacetEnergy",
    "SlopeDistribution",
    "beckmann_brdf",
    "beckmann_lambda",
    "brdf",
    "facet_albedo",
    "facet_brdf",
    "facet_slopes",
    "gridded_brdf",
    "heavy_upsampling",
    "masked_steps_plan",
    "rough_and_upsampled",
    "route",
    "route_summary",
    "slope_distribution",
]
