"""Coherence-dependent BRDF of a measured surface patch (Steinberg & Yan 2021, Eqs. 42-44).

For natural light from a spherical source of angular radius :math:`\\alpha` (:math:`\\sin\\alpha =
\\rho/s`) the BRDF of the patch is, in the normalised form of physics.md Sec. 5.3 (default,
``model="rr"``),

.. math::

    f(\\Omega', \\hat e, \\lambda) = \\frac{4\\cos\\theta_i\\cos\\theta_o}
    {(\\cos\\theta_i+\\cos\\theta_o)^2}\\,\\bar Q\\,\\frac{S_\\gamma(\\mathbf G_0)}{\\lambda^2 A_w},
    \\qquad S_\\gamma(\\mathbf G_0) = \\mathcal F\\{\\mathcal A_\\gamma\\,\\mu\\}(\\mathbf G_0)

(1/sr), with :math:`\\mathbf G_0 = k(\\hat e_\\perp + \\Omega'_\\perp)`, :math:`\\gamma =
k(\\cos\\theta_i + \\cos\\theta_o)`, :math:`\\mu` the degree of coherence of the source on the
surface and :math:`\\bar Q` Church's polarisation factor for natural light. It reduces to the
Fresnel reflectance for a flat mirror, to Rayleigh-Rice for smooth surfaces and to the coherent
speckle :math:`|T|^2` as the source shrinks. ``model="paper"`` uses the paper's literal
obliquity :math:`\\mathrm{tr}[\\mathbf{HQ}(\\mathbf{HQ})^\\dagger]/(2\\cos\\theta_i\\cos\\theta_o)`
instead of :math:`C\\bar Q` (Eq. 42 read literally; it counts obliquity twice, physics.md 5.6),
for comparison only.

:math:`C\\bar Q` is the ``"church"`` polarisation treatment; :func:`brdf` uses ``"auto"`` by
default (``polarization=``, :mod:`scatterkit.treatment`): Church's factor on the first-order
part :math:`e^{-g}\\gamma^2S_h` of the spectrum, the tangent-plane (Kirchhoff) factor with the
patch's Smith shadowing-masking on a share :math:`1-e^{-g}` of the rest, and the flatland
engine's energy compensation (docs/regime-map.md).

Two evaluation methods share the same physics (registry :data:`BRDF_METHODS`):

``"levels"`` (default)
    The smoothed lobe is split into a coherent and a residual part,

    .. math::

        S_\\gamma(\\mathbf G_0) = |c(\\gamma)|^2\\,\\mathcal F\\{\\mathcal A_w\\mu\\}(\\mathbf G_0)
        + \\sum_l L_l(\\gamma)\\,\\mathcal F\\{\\mathcal R_l\\mu\\}(\\mathbf G_0),

    with :math:`c(\\gamma) = \\langle e^{-i\\gamma h}\\rangle_{w^2}` at each direction's own
    :math:`\\gamma`, :math:`\\mathcal A_w` the window's autocorrelation (the specular beam and
    its diffraction sidelobes, the source image) and :math:`\\mathcal R_l` the autocorrelation of
    :math:`|T|^2 - |c|^2|W|^2` at the :math:`\\gamma` level l (diffuse light and its
    interference with the beam; :mod:`scatterkit.response`). The coherent part is evaluated at
    each direction's own :math:`\\mathbf G_0`: by a series in the source size (small sources,
    complete maps) or by the direct lag sum where its log-interpolated FFT grid is not good
    enough. The residual lobes of the levels are combined with cubic Lagrange weights in
    :math:`\\gamma` on the zero-padded FFT grid, integrated there (albedo) and interpolated to
    the directions (quintic), with direct lag sums per level where the interpolation is not
    good enough. float64 throughout. Every value comes with ``rel_error``, the route's own
    estimate of its relative error against ``"exact"`` (variable ``brdf_rel_error``).
``"exact"``
    Brute force: for every (wavelength, direction) the exact :math:`\\gamma`, a fresh
    autocorrelation and a direct Fourier sum of :math:`\\mathcal A\\mu` at the exact
    :math:`\\mathbf G_0`, float64; the albedo with every bin of the FFT grid at its own
    :math:`\\gamma` (a Taylor series of the field in :math:`\\gamma`). Only for small maps; it is
    the reference the fast route is tested against.

Accuracy (measured, ``benchmarks/bench_brdf_accuracy.py``; docs/brdf-accuracy.md): wherever the
exact BRDF is at least max(1e-9 /sr, 1e-12 of the peak), the default route is within a few
tenths of a percent at the 95th percentile of directions; below that level it invents no floor.

References
----------
Steinberg, S. and Yan, L.-Q. (2021). A Generic Framework for Physical Light Transport.
ACM Trans. Graph. 40(4). Church, E. L. et al. (1979) for the polarisation factors.
"""

from __future__ import annotations

from .dataset import ERROR_DESCRIPTION, brdf, dataset_layout, lobe_summary
from .engine import BRDF_METHODS, check_patch_vs_coherence, evaluate, level_pairs
from .exact import EXACT_ALBEDO_MAX_WORK, EXACT_ALBEDO_TERMS
from .grid import (
    DEFAULT_POLARIZATION,
    ERROR_SAFETY,
    GRAZING_R2,
    MODELS,
    REFINE_BELOW_BINS,
    Lobe,
    direction_grid,
    frame,
    obliquity_factor,
)
from .interpolation import lagrange4
from .sums import (
    DIRECT_COHERENT_FRACTION,
    DIRECT_COHERENT_MIN_WORK,
    DIRECT_RESIDUAL_FRACTION,
    DIRECT_RESIDUAL_MIN_WORK,
    DIRECT_WORK_FRACTION,
    POINTWISE_COHERENT_MAX_B,
    POINTWISE_COHERENT_MAX_WORK,
    RESIDUAL_PHASE_CACHE_BYTES,
)

__all__ = [
    "BRDF_METHODS",
    "DEFAULT_POLARIZATION",
    "DIRECT_COHERENT_FRACTION",
    "DIRECT_COHERENT_MIN_WORK",
    "DIRECT_RESIDUAL_FRACTION",
    "DIRECT_RESIDUAL_MIN_WORK",
    "DIRECT_WORK_FRACTION",
    "ERROR_DESCRIPTION",
    "ERROR_SAFETY",
    "EXACT_ALBEDO_MAX_WORK",
    "EXACT_ALBEDO_TERMS",
    "GRAZING_R2",
    "MODELS",
    "POINTWISE_COHERENT_MAX_B",
    "POINTWISE_COHERENT_MAX_WORK",
    "REFINE_BELOW_BINS",
    "RESIDUAL_PHASE_CACHE_BYTES",
    "Lobe",
    "brdf",
    "check_patch_vs_coherence",
    "dataset_layout",
    "direction_grid",
    "evaluate",
    "frame",
    "lagrange4",
    "level_pairs",
    "lobe_summary",
    "obliquity_factor",
]
