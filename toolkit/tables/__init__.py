"""BRDF tables over incidence and source coherence, and the executors that compute them.

A table samples the coherence-dependent BRDF of Steinberg & Yan 2021 (Eqs. 42-44, see
:mod:`scatterkit.lobe`) over a grid of incidence angles :math:`\\theta_i` and angular source
sizes :math:`\\rho/s` (in the far-field model only the ratio of source radius to distance
enters, physics.md 9.5). The source-independent part, the frequency response of Eq. 43
(:class:`scatterkit.response.FrequencyResponse`), is computed once per incidence and reused
for every source of that incidence; only the coherence weighting of Eq. 44 is repeated per
source.

Sweeps are cut into chunks (one incidence, a block of sources). Each finished chunk is written
atomically (a temporary file in the same folder, then :func:`os.replace`) into
``<output>.parts/``; a rerun skips the chunks found there, and the final file is assembled
atomically as well, so an interruption at any point leaves no corrupt table.

Layout of the table file (netCDF-4, engine ``h5netcdf``)
--------------------------------------------------------
Dimensions ``theta_i`` (rad), ``source_ratio`` (:math:`\\rho/s`, dimensionless, the index
coordinate of the source axis), ``wavelength`` (m), ``v`` and ``u`` (direction cosines
:math:`e_y`, :math:`e_x` of the outgoing direction in the map frame, pixel centres over
[-1, 1], as :func:`scatterkit.lobe.direction_grid`).

``brdf`` (theta_i, source_ratio, wavelength, v, u), float32, 1/sr
    Natural (unpolarised) incident light, polarisation-blind detection; NaN outside the unit
    disk and outside the cone the pitch resolves.
``brdf_rel_error`` (theta_i, source_ratio, wavelength, v, u), float32, 1
    The engine's estimate of the relative error of each ``brdf`` value against its exact
    evaluation (:func:`scatterkit.lobe.brdf`, docs/brdf-accuracy.md); inf where the value is
    0, NaN where ``brdf`` is NaN.
``brdf_luminance`` (theta_i, source_ratio, v, u), float32, 1/sr
    Luminance-weighted BRDF under the table's illuminant.
``albedo`` (theta_i, source_ratio, wavelength), ``albedo_specular`` (theta_i, wavelength)
    Directional-hemispherical reflectance and its coherent part.
``source_distance`` (source_ratio), m, and ``angular_radius`` (source_ratio), rad
    Non-index coordinates: the distances the user asked for (NaN when the sweep was given
    in angular radii) and :math:`\\arcsin(\\rho/s)`.
``n``, ``kappa`` (wavelength)
    Refractive index of the material.
``mueller`` (theta_i, source_ratio, wavelength, v, u, row, col), float32, 1/sr (``polarimetric``)
    The Mueller-matrix BRDF of every entry, SCATMECH's Stokes convention in the s/p frames of
    :mod:`scatterkit.mueller` (row: scattered Stokes index, col: incident); ``mueller[..., 0,
    0]`` is ``brdf``. 64 bytes per value of ``brdf`` (9 x 16 x 32 x 64^2 x 64 B = 1.2 GB
    in memory at assembly for the default grid, less on disk: compressed).

A path tracer interpolates linearly in ``theta_i``, in :math:`\\log(\\rho/s)` and in the
direction cosines. Memory: the table takes ``8 n_theta n_source n_wavelength resolution^2``
bytes (``brdf`` and ``brdf_rel_error``, float32 each: 9 x 16 x 32 x 64^2 x 8 B = 151 MB at the
default resolution 64; 604 MB at 128); the
assembly holds it in memory once, a worker holds one chunk plus one frequency response.

Executors
---------
:func:`make_executor` returns a :class:`concurrent.futures.Executor` with one extra method,
``share(obj)``: local processes (default; the shared objects reach each worker process once,
through the pool initialiser), an existing Dask distributed cluster (``scheduler=ADDRESS``;
shared objects are scattered to every worker once) or the calling process (``workers=0``).
``scatterkit fit`` uses the same helper for independent fits.

References
----------
Steinberg, S. and Yan, L.-Q. (2021). A Generic Framework for Physical Light Transport.
ACM Trans. Graph. 40(4), Sec. 8.1, Eqs. 42-44.
"""

from __future__ import annotations

from .chunks import SurfacePayload, check_grid, compute_chunk
from .executors import ExecutorError, make_executor
from .spec import SweepError, TableSpec, parse_grid
from .sweep import TableResult, brdf_table, make_spec

__all__ = [
    "ExecutorError",
    "SurfacePayload",
    "SweepError",
    "TableResult",
    "TableSpec",
    "brdf_table",
    "check_grid",
    "compute_chunk",
    "make_executor",
    "make_spec",
    "parse_grid",
]
