"""Limits and sizes of the geometric-optics route and of its choice against the wave route."""

from __future__ import annotations

import contextvars

#: What the geometric route neglects, as stored in ``route_limits``.
ROUTE_LIMITS = (
    "geometric optics (Kirchhoff tangent plane, stationary phase), single scattering: valid "
    "when the rms height and the radii of curvature are well above the wavelength; no "
    "diffraction, speckle or source coherence (the source's size enters only as the blur by "
    "its image); light masked by the surface is lost (masking_loss), not scattered again; "
    "slopes finer than the pitch absent"
)


#: Azimuth nodes of the Smith Lambda table (over 2 pi).
LAMBDA_AZIMUTHS = 128


#: Polar nodes of the Smith Lambda table (over [0, pi/2]).
LAMBDA_POLAR = 1025


#: Largest number of facets used for the Lambda table (a deterministic stride beyond it).
LAMBDA_MAX_SAMPLES = 1 << 20


#: Histogram bins of the projected slopes behind the Lambda table.
LAMBDA_BINS = 8192


#: Largest number of facets used for the quantiles (robust scales, grid range).
QUANTILE_MAX_SAMPLES = 1 << 18


#: Facets per chunk of :func:`facet_albedo` (bounds its temporaries to about 250 MB).
ALBEDO_CHUNK = 1 << 21


#: Largest number of KDE grid cells along an axis.
KDE_MAX_CELLS = 1024


#: Warn when the coherent (specular) part exceeds this fraction of the albedo.
COHERENT_FRACTION_LIMIT = 0.01


#: A smooth map keeps the wave route with the points at unsampleable steps masked when they are
#: at most this fraction of rtol of its measured points (their scatter is then below rtol / 10).
STEP_MASK_FRACTION = 0.1


#: A smooth map that the wave route would upsample into FFT arrays larger than this (bytes,
#: complex64; the route then needs several times that and recomputes its levels) has the
#: points at its few unsampleable steps masked instead, when they are few (STEP_MASK_FRACTION).
WAVE_FFT_BYTES_LIMIT = 5e8


#: Warn when the source's angular radius exceeds this fraction of the lobe's width.
SOURCE_BLUR_LIMIT = 0.25


#: A rough map (coherent fraction at 550 nm below COHERENT_FRACTION_LIMIT) that the wave route
#: could only sample by spline upsampling of at least this factor takes the geometric route:
#: at 4x, 15 of every 16 samples of the reflected field would be made of interpolated heights
#: (detail the instrument did not measure), the pitch is several times coarser than the field
#: needs, and the cost grows as the factor to the fourth power (levels x FFT size; a 64^2 map
#: at 2.5 um pitch and 1 um rms needs 29x: over 10 minutes). There the Rayleigh parameter is
#: far above 1 and no specular part is left: geometric optics is the limit of the wave physics.
GEOMETRIC_UPSAMPLING_MIN = 4


_IN_WAVE_ROUTE: contextvars.ContextVar[bool] = contextvars.ContextVar(
    "scatterkit_in_wave_route", default=False)
