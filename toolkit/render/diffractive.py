"""Diffractive surfaces for the path tracer: scatterkit BRDF tables as numba-ready arrays.

A diffractive material is a measured height map whose coherence-dependent BRDF
(Steinberg & Yan 2021, Eqs. 42-44; :mod:`scatterkit.lobe`) was tabulated by
:func:`scatterkit.tables.brdf_table` over incidence angles :math:`\\theta_i` and source sizes
:math:`\\rho/s` (``mode = "wave"``), or the geometric-optics (Kirchhoff stationary-phase)
slope-distribution BRDF of the same height map (``mode = "geometric"``). :func:`build_stack`
concatenates every material of a scene into one :class:`DiffractiveStack` of flat arrays and
offsets; the kernels :func:`dif_eval`, :func:`dif_specular`, :func:`dif_sample` and
:func:`dif_pdf` run inside the integrator once per path vertex and allocate nothing.

Frames and directions
---------------------
At a hit the local frame is x = the map's x axis (the object's tangent projected), y = n x x,
z = n. ``wi`` points from the surface toward the (virtual) source centre, ``wo`` toward the
viewer, both unit vectors in that frame with z > 0 on the lit side. A table's incidence
azimuth ``phi_i`` is measured toward the source from +x, so its mirror direction lies at
direction cosines :math:`(u, v) = -\\sin\\theta_i(\\cos\\phi_i, \\sin\\phi_i)`
(physics.md 1.3, 1.5). Every BRDF below is in 1/sr and :math:`\\cos\\theta_o\\,d\\Omega_o =
du\\,dv` (physics.md 1.5), so a hemispherical integral of :math:`f\\cos\\theta_o` is the
integral of :math:`f` over the unit disk of :math:`(u, v)`.

Interpolation (:func:`dif_eval`)
--------------------------------
* Source size: linear in :math:`\\log(\\rho/s)`, clamped to the table's range (ratios above the
  largest tabulated one: coherence is already lost; a tabulated ratio 0 counts as
  :data:`RATIO_FLOOR`).
* Incidence angle: linear in :math:`\\theta_i` (clamped), **at a fixed surface frequency**:
  the node :math:`\\theta_k` is looked up at :math:`\\hat e_\\perp + \\Omega'_\\perp -
  \\Omega'_{k\\perp}`, i.e. at the same :math:`\\mathbf G_0 = k(\\hat e_\\perp+\\Omega'_\\perp)`
  (physics.md 1.5, Eq. 43/44 depend on the incidence mainly through :math:`\\mathbf G_0`). The
  specular peak and the grating orders then stay where the grating equation puts them between
  nodes instead of splitting into two half-height copies.
* Direction: bilinear in (u, v) between the pixel centres of
  :func:`scatterkit.lobe.direction_grid` (NaN cells count as 0; outside the grid 0).
* Azimuth, by ``symmetry``: ``"isotropic"`` -- one table; ``wi`` and ``wo`` are rotated together
  about z by :math:`\\phi_i - \\phi_{wi}` (exact for a statistically isotropic surface).
  ``"mirror"`` -- tables with :math:`\\phi_i \\in [0, \\pi/2]`; ``wi`` is folded into that
  quadrant (u -> -u if its u < 0, v -> -v if its v < 0, the same reflection applied to ``wo``)
  and the two tables bracketing its azimuth are blended linearly in :math:`\\phi` (clamped at
  the ends), each looked up at the fixed surface frequency as for :math:`\\theta_i`.
  ``"none"`` -- tables over :math:`[0, 2\\pi)`, blended the same way with periodic wrap.
* Wavelength: the table's bins are resampled onto the scene's bin wavelengths at build time,
  linearly; a scene wavelength outside the table's range raises :class:`TableError`.

The delta split
---------------
A small source (angular radius ~1e-3 rad) gives a coherent specular peak far narrower than a
table cell :math:`h = 2/\\text{resolution}`; point samples of such a peak, interpolated
bilinearly, carry an arbitrary fraction of its energy (zero at normal incidence with an even
resolution, where the mirror direction falls between pixel centres). The source kernel is an
ellipse in direction cosines with semi-axes :math:`(\\rho/s)\\cos\\theta_k` (in the plane of
incidence) and :math:`\\rho/s` (physics.md 5.1). **Criterion**, per (theta, ratio) node: the
peak is *resolved* when the shorter semi-axis spans at least :data:`RESOLVED_SEMI_AXIS_CELLS`
= 2 cells, :math:`(\\rho/s)\\cos\\theta_k \\ge 2h`; the grid sum of the unit-integral ball kernel
is then within 10 % of 1 for the worst placement of the peak on the grid (3 % rms over
placements; 34 % worst at one cell), and the table is kept as it is. Otherwise the node is
*split*: the coherent part is carried as a mirror delta of reflectance ``albedo_specular``
(the table's :math:`\\bar Q_{spec}|\\langle e^{-i\\gamma h}\\rangle|^2`), returned by
:func:`dif_specular` and sampled by :func:`dif_sample`, and its point samples are taken out
of the grid, locally and without adding anything:

* **Footprint** (:func:`peak_footprint`): the cells whose centres lie within :math:`m` =
  :data:`PEAK_MARGIN_LAMBDA_OVER_L` :math:`\\lambda_{max}/L = 3\\lambda_{max}/L` of the kernel's
  ellipse (:math:`L` the patch side, :math:`\\lambda_{max}` the table's longest wavelength;
  :data:`PEAK_MARGIN_CELLS` = 2 cells when the table does not record :math:`L`;
  :func:`blank_radius` is the circle around it). Measured on flat-surface tables (the pure
  peak): beyond the kernel's edge the peak stays above 1e-2 / 1e-3 / 1e-4 / 1e-5 of its
  maximum up to 1.7 / 2.1 / 2.8 / 4.6 :math:`\\lambda/L` along the u and v axes through the
  mirror (Hann main lobe to :math:`2\\lambda/L`, first side lobes at 7e-4, the Keys
  interpolation's support; the separable window's side lobes lie along the axes), and the
  cells beyond :math:`3\\lambda/L` hold at most 2e-3 of ``albedo_specular``; on the test
  tables (patch 12.8 um, :math:`\\lambda_{max}/L` = 0.8 cells) the peak raises the table by
  more than 10 % / 1 % of its diffuse level up to 1.7 / 2.9 :math:`\\lambda/L`, on the example
  tables of ``examples/render`` (192 um, 0.23 cells) by more than 1 % up to 2.5
  :math:`\\lambda/L` = 0.6 cells (counting the cells where the peak exceeds 2e-6 of its
  maximum). The margin contains it and is no wider, so that no more of the lobe is touched
  than the peak touches: one to four cells at the small sources of the example tables, where
  the earlier :math:`\\max(2h, 2\\lambda_{max}/L)` around a circle of radius :math:`\\rho/s`
  blanked two cells or more on each side.
* **Background** under the peak, per footprint cell and bin: the larger of the linear
  interpolations along the cell's row and along its column between the first cells beyond the
  footprint (the one side there is where the other is outside the data; 0 where neither is).
  The table's u, v are the map's axes, along which brushing streaks and the orders of gratings
  and scratches cut along x or y lie: a streak crossing the footprint along a row or a column is
  followed by one of the two interpolations and missed by the other, so taking the larger keeps
  it where it is, at its width and level, and leaves the cells beside it alone (the smaller
  would cut a gap in it; a least-squares quadratic through a ring spreads it over the whole
  disk). Where the larger is an overestimate, less is removed: a cell never ends above its
  table value.
* **Removal**: of the excess :math:`e_i = \\max(0, f_i - b_i)` the part above a common level
  :math:`t` is cut, :math:`f_i \\to f_i - \\max(0, e_i - t)`, with :math:`t \\ge 0` such that the
  amount removed is :math:`R = \\min(\\sum e_i h^2, \\max(R_\\delta, \\sum f h^2 + R_\\delta -
  A))` (:math:`A` the table's albedo): the delta's reflectance, or more where the table's grid
  sum plus the delta would exceed the albedo (a peak point-sampled above its energy, which
  happens when the mirror falls near a cell centre), never more than the excess. The cells stay
  between their background and their table value, and what the grid keeps of an excess larger
  than :math:`R` (the top of a diffuse lobe under the peak, speckle) is a flat layer of height
  :math:`\\le t`, not a scaled copy of the peak (removing the excess in proportion, as a
  factor :math:`\\min(1, R_\\delta/\\sum e_i h^2)`, left a copy of the peak of 2-14 % of its
  height on the test tables, several times the lobe around it). Where the grid sum exceeds the
  albedo by more than :data:`OVERSAMPLED_FRACTION` = 2 % (the peak sampled well above its
  energy: the grid sums of resolved nodes match their albedo within 0.4 % on the test tables
  and 1.8 % on the example tables), the layer is also clipped at the brightest cell next to the
  footprint: what the albedo leaves room for there is light the grid missed elsewhere, not
  light at the mirror direction.

Energy: :math:`\\int f\\cos + R_\\delta = \\sum_{table} f h^2 - R + R_\\delta`. Where the table's
grid sum matched its albedo and the footprint holds the delta's energy (a peak sampled at its
energy: the test tables), that is the albedo; where the grid point-samples a peak far narrower
than a cell it holds a random fraction of it (the example tables' grid sums at their split
nodes are 0.02 to 2.2 times the albedo), the delta restores the coherent part exactly, and
the total is the diffuse light as the grid samples it plus :math:`R_\\delta`; what is
missing from the albedo then (narrow grating orders and streaks, speckle, sampled low by the
cell centres) is the table's deficit and is not filled in -- the earlier fill added it as a
bump at the mirror direction. Between a split and a resolved node the delta is weighted by
the split nodes' interpolation weights, so :math:`\\int f\\cos + R_\\delta` interpolates the
nodes' totals.

Accuracy: on the test tables (resolution 32) at the nodes :math:`\\int f\\cos\\,d\\Omega +
R_\\delta` equals the table's albedo within 0.75 % for split nodes up to 60 deg (the table's own
grid sum misses it by up to 0.4 %) and 0.15 % for resolved ones, except where a resolved peak
reaches the horizon (60 deg, rho/s = 0.3: 1-2.5 % off); the rest is the part of the bilinear
interpolant beyond the horizon. On the example tables (resolution 128, patch 192 um) the split
nodes' deficits :math:`1 - (\\sum f h^2 + R_\\delta)/A` are -34 % ... +31 % per bin (means over
nodes and bins +2.0 % to +6.9 % per table); the tables' own grid sums at those nodes are off
by -122 % ... +98 %. Negative deficits are nodes whose grid samples the diffuse light above
its energy outside the footprint (the brushing streak sampled on its crest).

Sampling (:func:`dif_sample`)
-----------------------------
First the delta, with probability :math:`P_\\delta = \\bar R_\\delta / (\\bar R_\\delta +
\\bar A_d)` (bars: means over the scene bins; :math:`A_d` the interpolated hemispherical
integral of the stored grids), weight :math:`R_\\delta / P_\\delta`. Otherwise a mixture of a
piecewise-constant 2D distribution over the (u, v) cells of the nearest node (cells weighted
by the mean over wavelength of :math:`\\tfrac12(f + \\text{box}_{3\\times3} f)`, so that the
bilinear spill of each cell into its neighbours is covered; marginal in v, conditional in u)
with probability :math:`1 - \\epsilon` and the cosine-weighted hemisphere with probability
:math:`\\epsilon` = :data:`DEFENSIVE_FRACTION` (defensive sampling: every direction where
:math:`f > 0` has a positive pdf). The pdf in solid angle is :math:`p(u, v)\\cos\\theta_o`, so
the weight is :math:`f\\cos\\theta_o/\\text{pdf} = f / p(u, v)` with the interpolated
:math:`f` of :func:`dif_eval`; :func:`dif_pdf` returns the same pdf (for MIS).

Geometric mode
--------------
Kirchhoff's stationary-phase limit: each facet of slope :math:`\\mathbf s = \\nabla h` mirrors
the light. From the central-difference slopes of the map (map frame) a histogram
:math:`P(s_x, s_y)` (unit integral) is built, symmetrised as ``symmetry`` declares (16
rotations for ``"isotropic"``, the four reflections for ``"mirror"``) and smoothed by one bin;
with the half vector :math:`\\mathbf h = (\\omega_i + \\omega_o)/|\\omega_i + \\omega_o|`,

.. math::

    f(\\omega_i, \\omega_o) = \\frac{F(\\omega_i\\cdot\\mathbf h)\\,
    P(-h_x/h_z, -h_y/h_z)}{4\\cos\\theta_i\\cos\\theta_o\\,h_z^4}

(no shadowing), with the conductor's Fresnel reflectance per scene bin
(:func:`scatterkit.polarization.fresnel_reflectance`, :math:`\\epsilon = (n + i\\kappa)^2`).
It is laid into the same stack layout -- one ratio node, :data:`GEOMETRIC_THETA_DEG`
incidence nodes, azimuth tables at 0 (isotropic), 0 and pi/2 (mirror) or every pi/2 (none) --
each cell holding the average of :math:`f` over 4 x 4 sub-samples of the cell (so the grid
sum is the hemispherical integral), and no delta part. For zero-mean slopes
:math:`\\int f\\cos\\theta_o d\\Omega_o = \\langle F(\\theta_d)(1 - \\mathbf s\\cdot\\Omega'_\\perp
/ \\cos\\theta_i)\\rangle` (facets whose mirror direction lies above the horizon), which is
:math:`F(\\theta_i) + \\sigma_\\parallel^2 (F''/2 - F'\\tan\\theta_i) + O(\\sigma^4)` for small
slopes of variance :math:`\\sigma_\\parallel^2` in the plane of incidence.

Memory
------
See :class:`DiffractiveStack`: the BRDF grids dominate, ``4 n_lambda resolution^2`` bytes per
(table, theta, ratio) node (float32), plus 8 bytes per cell for the sampling tables (float32
pmf and conditional CDF). A node equal to the same (theta, ratio) node of an earlier azimuth
table of its material -- normal incidence, the same for every azimuth -- is stored once.

References
----------
Steinberg, S. and Yan, L.-Q. (2021). A Generic Framework for Physical Light Transport.
ACM Trans. Graph. 40(4), Sec. 8.1, Eqs. 42-44. Walter, B. et al. (2007), Microfacet models for
refraction through rough surfaces (the slope-distribution form of the geometric BRDF).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from numba import njit, prange

from ..errors import ScatterkitValueError

__all__ = [
    "DEFENSIVE_FRACTION",
    "GEOMETRIC_THETA_DEG",
    "OVERSAMPLED_FRACTION",
    "PEAK_MARGIN_CELLS",
    "PEAK_MARGIN_LAMBDA_OVER_L",
    "RATIO_FLOOR",
    "RESOLVED_SEMI_AXIS_CELLS",
    "DiffractiveStack",
    "TableError",
    "TableInfo",
    "blank_radius",
    "build_stack",
    "dif_eval",
    "dif_pdf",
    "dif_sample",
    "dif_specular",
    "load_table_info",
    "peak_footprint",
    "peak_margin",
    "stack_nbytes",
]

#: A (theta, ratio) node keeps its specular peak in the grid when the shorter semi-axis of the
#: source kernel, ``ratio * cos(theta)``, spans at least this many cells (module docstring).
RESOLVED_SEMI_AXIS_CELLS = 2.0
#: At a split node the point-sampled peak is taken out of the cells within this many
#: ``lambda_max / L`` (L the patch side) of the source kernel's edge: the Hann main lobe, its
#: first side lobes and the Keys interpolation support (module docstring).
PEAK_MARGIN_LAMBDA_OVER_L = 3.0
#: The same margin in cells, for a table that does not record its patch size.
PEAK_MARGIN_CELLS = 2.0
#: A split node whose grid sum exceeds its albedo by more than this fraction has its peak
#: point-sampled above its energy: nothing of the peak is then left above the cells around it.
OVERSAMPLED_FRACTION = 0.02
#: Probability of the cosine-weighted branch of :func:`dif_sample` (defensive mixture).
DEFENSIVE_FRACTION = 0.1
#: A tabulated source ratio of 0 (a point source) sits at this ratio on the log axis.
RATIO_FLOOR = 1e-6
#: Incidence nodes of the geometric mode, degrees.
GEOMETRIC_THETA_DEG = tuple(float(x) for x in np.arange(0.0, 88.1, 2.0))
#: Direction-grid resolution of the geometric mode when no table gives one.
GEOMETRIC_RESOLUTION = 64

_SYMMETRIES = {"isotropic": 0, "mirror": 1, "none": 2}
_MODES = {"wave": 0, "geometric": 1}
_REQUIRED = ("brdf", "albedo", "albedo_specular")


class TableError(ScatterkitValueError):
    """A BRDF table file is missing, unreadable, not a scatterkit table or unusable."""


# -- table files ------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class TableInfo:
    """What a scatterkit BRDF table covers (read without loading the BRDF itself).

    Attributes
    ----------
    path : Path
        The file.
    theta_i_rad : (n_theta,) ndarray
        Incidence polar angles, rad, ascending.
    source_ratio : (n_source,) ndarray
        :math:`\\rho/s` of the tabulated sources, ascending.
    wavelengths_m : (n_wavelength,) ndarray
        Vacuum wavelengths of the table's bins, metres, ascending.
    wavelength_edges_m : (n_wavelength + 1,) ndarray or None
        Their bin edges, metres (None if the file has none).
    phi_i_rad : float
        Incidence azimuth from the map's +x axis toward the source, rad.
    resolution : int
        Direction-cosine samples per axis (cell :math:`2/\\text{resolution}`).
    material : str
        Name of the material the table was computed for.
    patch_size_m : (float, float)
        Size of the height-map patch, metres (NaN if not recorded).
    surface_file : str
        The height-map file the table was computed from ("" if none).
    """

    path: Path
    theta_i_rad: np.ndarray
    source_ratio: np.ndarray
    wavelengths_m: np.ndarray
    wavelength_edges_m: np.ndarray | None
    phi_i_rad: float
    resolution: int
    material: str
    patch_size_m: tuple[float, float]
    surface_file: str

    def covers_wavelengths(self, wavelengths_m: Any) -> bool:
        """Whether every given wavelength (m) lies inside the table's range (rel. 1e-9)."""
        wl = np.asarray(wavelengths_m, dtype=float)
        lo, hi = float(self.wavelengths_m[0]), float(self.wavelengths_m[-1])
        return bool(np.all((wl >= lo * (1 - 1e-9)) & (wl <= hi * (1 + 1e-9))))


def _readonly(a: Any) -> np.ndarray:
    out = np.array(a, dtype=np.float64)
    out.setflags(write=False)
    return out


def _open(path: Path) -> Any:
    """Open a table lazily with xarray/h5netcdf, or raise TableError in one line."""
    import xarray as xr

    path = Path(path)
    if not path.is_file():
        raise TableError(f"table file {path} does not exist")
    try:
        ds = xr.open_dataset(path, engine="h5netcdf")
    except Exception as exc:  # h5py/h5netcdf raise many kinds
        raise TableError(
            f"{path} is not a readable netCDF-4 table ({type(exc).__name__}: "
            f"{str(exc).splitlines()[0] if str(exc) else 'unreadable'})") from None
    missing = [v for v in _REQUIRED if v not in ds.variables]
    dims = ("theta_i", "source_ratio", "wavelength", "v", "u")
    if missing or set(ds["brdf"].dims) != set(dims):
        ds.close()
        what = f"no variable {missing[0]!r}" if missing else "brdf has the wrong dimensions"
        raise TableError(f"{path} is not a scatterkit BRDF table ({what}; make one with "
                         "`scatterkit table` / scatterkit.tables.brdf_table)")
    return ds


def load_table_info(path: str | Path) -> TableInfo:
    """Read the grids of a scatterkit BRDF table and check that it is one.

    Parameters
    ----------
    path : str or Path
        A file written by :func:`scatterkit.tables.brdf_table` (layout in
        :mod:`scatterkit.tables`).

    Returns
    -------
    TableInfo

    Raises
    ------
    TableError
        The file is missing or unreadable, is not a scatterkit table (variables ``brdf``,
        ``albedo``, ``albedo_specular`` with the table's dimensions), has grids that are not
        finite and ascending, or holds no finite albedo (NaN-only content).
    """
    path = Path(path)
    ds = _open(path)
    try:
        return _info_from_ds(ds, path)
    finally:
        ds.close()


def _info_from_ds(ds: Any, path: Path) -> TableInfo:
    """:func:`load_table_info` of a table already opened by :func:`_open`."""
    th = np.asarray(ds["theta_i"].values, dtype=float)
    ratio = np.asarray(ds["source_ratio"].values, dtype=float)
    wl = np.asarray(ds["wavelength"].values, dtype=float)
    res = int(ds.sizes["u"])
    if int(ds.sizes["v"]) != res:
        raise TableError(f"{path}: the direction grid is not square ({ds.sizes['v']} x {res})")
    for name, grid in (("theta_i", th), ("source_ratio", ratio), ("wavelength", wl)):
        if grid.size == 0 or not np.all(np.isfinite(grid)) or np.any(np.diff(grid) <= 0):
            raise TableError(f"{path}: coordinate {name!r} is empty, not finite or not "
                             "ascending")
    if th.min() < 0 or th.max() >= math.pi / 2 or ratio.min() < 0 or ratio.max() >= 1:
        raise TableError(f"{path}: theta_i must lie in [0, pi/2) and source_ratio in [0, 1)")
    albedo = np.asarray(ds["albedo"].values, dtype=float)
    if not np.any(np.isfinite(albedo)):
        raise TableError(f"{path}: the table holds no finite value (NaN-only albedo)")
    edges = (np.asarray(ds["wavelength_edges"].values, dtype=float)
             if "wavelength_edges" in ds.variables else None)
    attrs = ds.attrs
    phi = float(attrs.get("phi_i_rad", 0.0))
    if not math.isfinite(phi):
        raise TableError(f"{path}: attribute phi_i_rad is not finite")
    size = (float(attrs.get("patch_size_x_m", np.nan)),
            float(attrs.get("patch_size_y_m", np.nan)))
    return TableInfo(path=path, theta_i_rad=_readonly(th), source_ratio=_readonly(ratio),
                     wavelengths_m=_readonly(wl),
                     wavelength_edges_m=None if edges is None else _readonly(edges),
                     phi_i_rad=phi, resolution=res,
                     material=str(attrs.get("material", "")), patch_size_m=size,
                     surface_file=str(attrs.get("surface_file", "")))


# -- the stack --------------------------------------------------------------------------------
class DiffractiveStack(NamedTuple):
    """All diffractive materials of a scene as flat numba-ready arrays (C-contiguous).

    Indexing: material ``d`` owns the azimuth tables ``mat_tab0[d] .. + mat_ntab[d]``, the
    incidence grid ``theta_rad[mat_th0[d] : + mat_nth[d]]`` and the ratio grid
    ``log_ratio[mat_r0[d] : + mat_nr[d]]``. Its (theta, ratio) node ``(i, j)`` is material
    node ``m = mat_node0[d] + i * nr + j`` (delta data) and, in table ``t``, grid node
    ``k = tab_node0[t] + i * nr + j`` whose ``res x res`` cells are rows
    ``node_cell0[k] + iv * res + iu`` of ``brdf``/``pmf``/``cdf_u`` and whose rows are
    ``node_row0[k] + iv`` of ``cdf_v``. Grid nodes with identical grids in the tables of one
    material (the same (i, j), e.g. normal incidence) share their cells and rows: several
    ``k`` may have the same ``node_cell0[k]``. With ``N`` the number of grid nodes (sum over
    tables of n_theta n_ratio), ``N' <= N`` the distinct ones, ``C = N' res^2`` cells and
    ``n_lambda`` scene bins, the memory is ``C (4 n_lambda + 8) + 8 N' res + 40 N`` bytes: a
    9 x 16 table at resolution 64 with 16 bins is 9 x 16 x 4096 x (64 + 8) B = 42 MB (38 MB of
    it the BRDF); a geometric material (45 theta nodes, one ratio) at resolution 64 with 16
    bins is 13 MB per azimuth table.

    Attributes
    ----------
    wavelengths_m : (n_lambda,) float64
        The scene's bin wavelengths, metres (the length of every ``out`` array).
    mat_mode, mat_symmetry : (n_mat,) int32
        0 wave / 1 geometric; 0 isotropic / 1 mirror / 2 none.
    mat_res : (n_mat,) int32
        Direction-grid resolution.
    mat_tab0, mat_ntab : (n_mat,) int32
        First azimuth table and their number.
    mat_th0, mat_nth, mat_r0, mat_nr : (n_mat,) int32
        Offsets and sizes of the incidence and ratio grids.
    mat_node0 : (n_mat,) int64
        First material (theta, ratio) node.
    theta_rad, sin_theta : (sum n_theta,) float64
        Incidence nodes, rad, and their sines.
    log_ratio : (sum n_ratio,) float64
        :math:`\\log(\\max(\\rho/s, \\text{RATIO\\_FLOOR}))` of the ratio nodes.
    node_delta : (n_mnodes,) uint8
        1 where the node's specular peak is split off as a delta (module docstring).
    spec : (n_mnodes, n_lambda) float64
        Delta reflectance per bin (``albedo_specular``, 0 where not split).
    spec_mean : (n_mnodes,) float64
        Its mean over the bins.
    tab_phi, tab_cos, tab_sin : (n_tab,) float64
        Azimuth of each table's incidence, rad, ascending within a material, and its cos/sin.
    tab_node0 : (n_tab,) int64
        First grid node of each table.
    node_cell0, node_row0 : (N,) int64
        First cell (row of ``brdf``) and first row (of ``cdf_v``) of each grid node (shared
        by identical nodes of one material).
    node_diffuse : (N,) float64
        Mean over the bins of :math:`\\sum f h^2` of the stored grid (hemispherical integral
        of the non-delta part), for the delta probability.
    brdf : (C, n_lambda) float32
        BRDF in 1/sr at the cell centres, NaN replaced by 0, delta split off; 4 n_lambda B/cell.
    pmf : (C,) float32
        Probability of each cell in its node's sampling distribution, computed from the stored
        CDFs (``(cdf_v[iv] - cdf_v[iv-1]) (cdf_u[iu] - cdf_u[iu-1])``, so that it is the
        probability with which :func:`dif_sample` picks the cell); 4 B/cell.
    cdf_u : (C,) float32
        Conditional CDF along u within each row (value at the cell's right edge); 4 B/cell.
    cdf_v : (N' res,) float64
        Marginal CDF over the rows of each node (value at the row's upper edge); 8 B/row.
    """

    wavelengths_m: np.ndarray
    mat_mode: np.ndarray
    mat_symmetry: np.ndarray
    mat_res: np.ndarray
    mat_tab0: np.ndarray
    mat_ntab: np.ndarray
    mat_th0: np.ndarray
    mat_nth: np.ndarray
    mat_r0: np.ndarray
    mat_nr: np.ndarray
    mat_node0: np.ndarray
    theta_rad: np.ndarray
    sin_theta: np.ndarray
    log_ratio: np.ndarray
    node_delta: np.ndarray
    spec: np.ndarray
    spec_mean: np.ndarray
    tab_phi: np.ndarray
    tab_cos: np.ndarray
    tab_sin: np.ndarray
    tab_node0: np.ndarray
    node_cell0: np.ndarray
    node_row0: np.ndarray
    node_diffuse: np.ndarray
    brdf: np.ndarray
    pmf: np.ndarray
    cdf_u: np.ndarray
    cdf_v: np.ndarray


def stack_nbytes(stack: DiffractiveStack) -> int:
    """Bytes held by the arrays of a stack."""
    return int(sum(np.asarray(a).nbytes for a in stack))


@dataclass
class _Material:
    """One material on its way into the stack (Python side of :func:`build_stack`)."""

    mode: int
    symmetry: int
    res: int
    theta: np.ndarray            # (nth,)
    ratio: np.ndarray            # (nr,)
    phis: list[float]
    grids: list[np.ndarray]      # per table: (nth, nr, res, res, nl) float32, zeros for NaN
    delta: np.ndarray            # (nth, nr) bool
    spec: np.ndarray             # (nth, nr, nl) float64 (0 where not split)


def _resample_matrix(src_wl: np.ndarray, dst_wl: np.ndarray, what: str) -> np.ndarray:
    """Linear-interpolation weights (n_dst, n_src) from the table's wavelengths to the scene's."""
    lo, hi = src_wl[0], src_wl[-1]
    bad = (dst_wl < lo * (1 - 1e-9)) | (dst_wl > hi * (1 + 1e-9))
    if np.any(bad):
        raise TableError(
            f"{what}: the scene's wavelengths {dst_wl.min() * 1e9:.5g}-{dst_wl.max() * 1e9:.5g} "
            f"nm are not inside the table's {lo * 1e9:.5g}-{hi * 1e9:.5g} nm")
    mat = np.zeros((dst_wl.size, src_wl.size))
    if src_wl.size == 1:
        mat[:, 0] = 1.0
        return mat
    x = np.clip(dst_wl, lo, hi)
    i = np.clip(np.searchsorted(src_wl, x, side="right") - 1, 0, src_wl.size - 2)
    w = (x - src_wl[i]) / (src_wl[i + 1] - src_wl[i])
    rows = np.arange(dst_wl.size)
    mat[rows, i] += 1.0 - w
    mat[rows, i + 1] += w
    return mat


def _cell_centres(res: int) -> tuple[np.ndarray, np.ndarray]:
    from ..lobe import direction_grid

    u, v = direction_grid(res)
    uu, vv = np.meshgrid(u, v)  # [iv, iu]
    return uu, vv


def _is_resolved(ratio: float, theta: float, res: int) -> bool:
    """The delta-split criterion of one (theta, ratio) node (module docstring)."""
    return ratio * math.cos(theta) >= RESOLVED_SEMI_AXIS_CELLS * 2.0 / res


def peak_margin(resolution: int, lam_over_l: float = math.nan) -> float:
    """How far (direction cosines) beyond the source kernel's edge a split node's point-sampled
    peak raises the table: :data:`PEAK_MARGIN_LAMBDA_OVER_L` :math:`\\lambda_{max}/L`, or
    :data:`PEAK_MARGIN_CELLS` cells of :math:`2/\\text{resolution}` when the patch size is
    unknown (``lam_over_l`` NaN or not positive)."""
    if lam_over_l > 0.0 and math.isfinite(lam_over_l):
        return PEAK_MARGIN_LAMBDA_OVER_L * lam_over_l
    return PEAK_MARGIN_CELLS * 2.0 / resolution


def blank_radius(ratio: float, resolution: int, lam_over_l: float = math.nan) -> float:
    """Radius (direction cosines) of the disk around the mirror direction that contains the
    footprint of a split node's peak (:func:`peak_footprint`): :math:`\\rho/s` +
    :func:`peak_margin`."""
    return ratio + peak_margin(resolution, lam_over_l)


def peak_footprint(uu: np.ndarray, vv: np.ndarray, mu: float, mv: float, phi: float,
                   semi_in: float, semi_across: float, margin: float) -> np.ndarray:
    """Cells whose centres lie within ``margin`` of the source kernel's ellipse (inside
    included): centre (mu, mv), semi-axes ``semi_in`` along the plane of incidence (azimuth
    ``phi``) and ``semi_across`` across it. Returns a boolean array shaped like ``uu``."""
    du = uu - mu
    dv = vv - mv
    x = du * math.cos(phi) + dv * math.sin(phi)
    y = -du * math.sin(phi) + dv * math.cos(phi)
    out = np.hypot(x, y) < margin
    near = (np.abs(x) < semi_in + margin) & (np.abs(y) < semi_across + margin) & ~out
    if (semi_in > 0.0 or semi_across > 0.0) and near.any():
        xs, ys = x[near], y[near]
        with np.errstate(divide="ignore", invalid="ignore"):
            inside = (np.where(semi_in > 0, (xs / semi_in) ** 2, np.where(xs == 0, 0.0, np.inf))
                      + np.where(semi_across > 0, (ys / semi_across) ** 2,
                                 np.where(ys == 0, 0.0, np.inf))) <= 1.0
        t = np.linspace(0.0, 2.0 * math.pi, 720, endpoint=False)
        bx, by = semi_in * np.cos(t), semi_across * np.sin(t)      # the ellipse's edge
        dist = np.hypot(xs[:, None] - bx[None, :], ys[:, None] - by[None, :]).min(axis=1)
        out[near] = inside | (dist < margin)
    return out


def _line_background(grid: np.ndarray, known: np.ndarray, region: np.ndarray) -> np.ndarray:
    """Along every row of ``region`` (a convex set of cells), the linear interpolation between
    the first cells beyond it on either side (constant where only one of them is ``known``,
    NaN where neither is), for the cells of the region: (res, res, nl), NaN outside it."""
    res = grid.shape[1]
    out = np.full(grid.shape, np.nan)
    for iv in np.flatnonzero(region.any(axis=1)):
        cols = np.flatnonzero(region[iv])
        lo, hi = int(cols[0]) - 1, int(cols[-1]) + 1
        left = grid[iv, lo].astype(np.float64) if lo >= 0 and known[iv, lo] else None
        right = grid[iv, hi].astype(np.float64) if hi < res and known[iv, hi] else None
        if left is not None and right is not None:
            w = ((cols - lo) / (hi - lo))[:, None]
            out[iv, cols] = (1.0 - w) * left[None, :] + w * right[None, :]
        elif left is not None or right is not None:
            out[iv, cols] = left if left is not None else right
    return out


def _cut_level(excess: np.ndarray, energy: np.ndarray) -> np.ndarray:
    """Per column of ``excess`` (n, nl), the level t >= 0 with sum(max(0, excess - t)) =
    ``energy`` (nl,), or 0 where the whole excess is less than the energy."""
    n = excess.shape[0]
    top = -np.sort(-excess, axis=0)                                   # descending
    cum = np.cumsum(top, axis=0)
    level = (cum - energy[None, :]) / np.arange(1, n + 1)[:, None]    # cutting the k largest
    below = np.vstack([top[1:], np.zeros((1, top.shape[1]))])
    k = np.argmax(level >= below, axis=0)          # the first k whose level clears the next
    out = level[k, np.arange(top.shape[1])]
    return np.where(cum[-1] > energy, np.maximum(out, 0.0), 0.0)


def _remove_peak(grid: np.ndarray, valid: np.ndarray, region: np.ndarray,
                 energy: np.ndarray, albedo: np.ndarray | None = None) -> np.ndarray:
    """Take the point-sampled coherent peak out of one node's grid, locally.

    ``grid`` (res, res, nl) is modified in place; ``valid`` (res, res) marks cells with data;
    ``region`` the peak's footprint (:func:`peak_footprint`); ``energy`` (nl,) the delta's
    reflectance and ``albedo`` (nl,) the node's albedo, both in units of the grid sum (divided
    by the cell area). In the footprint, the background ``b`` is the larger of the linear
    interpolations along the cell's row and along its column from the first cells beyond the
    footprint; of the excess ``e = max(0, f - b)`` the part above a common level ``t`` is
    removed, ``f -= max(0, e - t)``: no cell goes below its background or above its table value.
    The amount cut is ``min(sum e, max(energy, sum f + energy - albedo))``: the delta's
    reflectance, or more where the grid sum plus the delta would exceed the albedo (a peak
    point-sampled above its energy), never more than the excess (module docstring). Where the
    grid sum exceeds the albedo by more than :data:`OVERSAMPLED_FRACTION`, no footprint cell is
    left above the brightest known cell next to the footprint either. Returns what was removed
    per bin (grid-sum units).
    """
    nl = grid.shape[-1]
    blank = region & valid
    if not blank.any():
        return np.zeros(nl)
    known = valid & ~region
    along_u = _line_background(grid, known, region)
    along_v = np.swapaxes(_line_background(np.swapaxes(grid, 0, 1), known.T, region.T), 0, 1)
    # the larger of the two where both exist, the one there is, else 0 (no neighbour known)
    back = np.nan_to_num(np.fmax(along_u[blank], along_v[blank]), nan=0.0)
    orig = grid[blank].astype(np.float64)                            # (n_blank, nl)
    excess = np.maximum(orig - back, 0.0)
    spec = np.maximum(np.asarray(energy, dtype=float), 0.0)
    target = spec
    high = np.zeros(spec.shape, bool)
    if albedo is not None:
        alb = np.asarray(albedo, dtype=float)
        over = grid.sum(axis=(0, 1), dtype=np.float64) - alb      # the grid's own surplus
        ok = np.isfinite(over)
        target = np.where(ok, np.maximum(spec, spec + over), spec)
        high = ok & (over > OVERSAMPLED_FRACTION * alb)
    new = orig - np.maximum(excess - _cut_level(excess, target)[None, :], 0.0)
    # a peak sampled well above its energy: nothing of it left brighter than the cells around
    around = np.zeros_like(region)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            around |= np.roll(np.roll(region, dy, axis=0), dx, axis=1)
    around &= known
    if high.any() and around.any():
        top = grid[around].max(axis=0).astype(np.float64)
        new = np.where(high[None, :], np.minimum(new, np.maximum(top[None, :], back)), new)
    grid[blank] = new.astype(grid.dtype)
    return (orig - new).sum(axis=0)


def _load_wave(spec: Any, tables: list[Path], sym: int, wl: np.ndarray, label: str) -> _Material:
    # every file is opened once: the checks of all tables first, then the data from the same
    # handles (opening a netCDF file with xarray costs more than reading a small table)
    opened: list[Any] = []
    try:
        infos = []
        for p in tables:
            opened.append(_open(Path(p)))
            infos.append(_info_from_ds(opened[-1], Path(p)))
        return _load_wave_open(list(zip(opened, infos, strict=True)), sym, wl, label)
    finally:
        for ds in opened:
            ds.close()


def _load_wave_open(handles: list[tuple[Any, TableInfo]], sym: int, wl: np.ndarray,
                    label: str) -> _Material:
    datasets = {id(info): ds for ds, info in handles}
    infos = [info for _, info in handles]
    first = infos[0]
    for info in infos[1:]:
        same = (info.resolution == first.resolution
                and info.theta_i_rad.shape == first.theta_i_rad.shape
                and np.allclose(info.theta_i_rad, first.theta_i_rad, rtol=0, atol=1e-9)
                and info.source_ratio.shape == first.source_ratio.shape
                and np.allclose(info.source_ratio, first.source_ratio, rtol=1e-9, atol=0))
        if not same:
            raise TableError(f"{label}: tables {first.path} and {info.path} differ in their "
                             "theta_i, source_ratio or resolution grids (they must share them)")
    phis = [_table_phi(info, sym, label) for info in infos]
    order = np.argsort(phis, kind="stable")
    phis = [phis[i] for i in order]
    infos = [infos[i] for i in order]
    if len(set(np.round(phis, 9))) != len(phis):
        raise TableError(f"{label}: two tables have the same incidence azimuth")
    res = first.resolution
    theta = np.asarray(first.theta_i_rad)
    ratio = np.asarray(first.source_ratio)
    uu, vv = _cell_centres(res)
    inside = uu * uu + vv * vv < 1.0
    cell = 2.0 / res
    delta = np.array([[not _is_resolved(float(r), float(t), res) for r in ratio]
                      for t in theta])
    grids = []
    spec_sum = np.zeros((theta.size, wl.size))
    for info, phi in zip(infos, phis, strict=True):
        ds = datasets[id(info)]
        brdf = np.asarray(ds["brdf"].transpose("theta_i", "source_ratio", "wavelength",
                                               "v", "u").values, dtype=np.float32)
        aspec = np.asarray(ds["albedo_specular"].transpose("theta_i", "wavelength").values,
                           dtype=float)
        albedo = np.asarray(ds["albedo"].transpose("theta_i", "source_ratio",
                                                   "wavelength").values, dtype=float)
        finite = np.isfinite(brdf)
        node_ok = finite.any(axis=(2, 3, 4))
        if not node_ok.all():
            i, j = np.argwhere(~node_ok)[0]
            raise TableError(f"{info.path}: the BRDF at theta_i = {math.degrees(theta[i]):.4g} "
                             f"deg, rho/s = {ratio[j]:.4g} is NaN everywhere")
        valid_all = finite.any(axis=2) & inside                    # (nth, nr, res, res)
        brdf = np.where(finite, brdf, np.float32(0.0))
        mat = _resample_matrix(info.wavelengths_m, wl, f"{label}: table {info.path}")
        # (nth, nr, nl_tab, res, res) -> (nth, nr, res, res, nl_scene)
        nz = mat != 0.0
        if np.all(nz.sum(axis=1) == 1) and np.all(mat[nz] == 1.0):
            # the scene's bins are table bins: a selection (what the product gives exactly)
            grid = np.ascontiguousarray(np.moveaxis(brdf, 2, -1)[..., np.argmax(nz, axis=1)],
                                        dtype=np.float32)
        else:
            grid = np.ascontiguousarray(
                np.tensordot(brdf, mat.astype(np.float32), axes=([2], [1])), dtype=np.float32)
        aspec_s = np.nan_to_num(aspec) @ mat.T                     # (nth, nl_scene)
        albedo_s = albedo @ mat.T                                  # (nth, nr, nl_scene)
        spec_sum += aspec_s
        patch = np.nanmin(np.asarray(info.patch_size_m, dtype=float))
        lam_l = float(info.wavelengths_m[-1]) / patch if np.isfinite(patch) else math.nan
        margin = peak_margin(res, lam_l)
        for i, t in enumerate(theta):
            mu = -math.sin(t) * math.cos(phi)
            mv = -math.sin(t) * math.sin(phi)
            for j, r in enumerate(ratio):
                if delta[i, j]:
                    if not np.all(np.isfinite(aspec[i])):
                        raise TableError(f"{info.path}: albedo_specular is NaN at theta_i = "
                                         f"{math.degrees(t):.4g} deg, needed for the delta")
                    region = peak_footprint(uu, vv, mu, mv, phi, float(r) * math.cos(t),
                                            float(r), margin)
                    _remove_peak(grid[i, j], valid_all[i, j], region, aspec_s[i] / cell**2,
                                 albedo_s[i, j] / cell**2)
        grids.append(grid)
    spec = np.where(delta[:, :, None], (spec_sum / len(infos))[:, None, :], 0.0)
    return _Material(mode=0, symmetry=sym, res=res, theta=theta, ratio=ratio, phis=phis,
                     grids=grids, delta=delta, spec=spec)


def _table_phi(info: TableInfo, sym: int, label: str) -> float:
    phi = info.phi_i_rad
    if sym == 1:
        if phi < -1e-9 or phi > math.pi / 2 + 1e-9:
            raise TableError(f"{label}: symmetry 'mirror' needs tables with phi_i in [0, 90] "
                             f"deg; {info.path} has {math.degrees(phi):.4g} deg")
        return min(max(phi, 0.0), math.pi / 2)
    if sym == 2:
        return phi % (2 * math.pi)
    return phi


# -- geometric mode ---------------------------------------------------------------------------
@njit(cache=True)
def _max_abs(sx, sy, c, s, mode, r, k):  # pragma: no cover - numba
    """max(|s_x'|, |s_y'|) of slope sample k in rotation r (mode 0) or as it is."""
    if mode == 0:
        a = abs(c[r] * sx[k] - s[r] * sy[k])
        b = abs(s[r] * sx[k] + c[r] * sy[k])
    else:
        a = abs(sx[k])
        b = abs(sy[k])
    return a if a >= b else b


@njit(cache=True)
def _max_abs_order_stats(sx, sy, c, s, mode, lo, hi):  # pragma: no cover - numba
    """Order statistics ``lo`` and ``hi`` (0-based ranks, ascending) of max(|s_x'|, |s_y'|)
    over the samples, rotated by every (c, s) in mode 0, without storing them all: a histogram
    of the values (a monotone binning) locates the bins that hold the two ranks; only their
    values are gathered and sorted."""
    nrot = c.size if mode == 0 else 1
    n = sx.size
    top = 0.0
    for r in range(nrot):
        for k in range(n):
            v = _max_abs(sx, sy, c, s, mode, r, k)
            if v > top:
                top = v
    nb = 1 << 16
    scale = nb / top if top > 0.0 else 0.0
    counts = np.zeros(nb, np.int64)
    for r in range(nrot):
        for k in range(n):
            counts[min(int(_max_abs(sx, sy, c, s, mode, r, k) * scale), nb - 1)] += 1
    below = 0
    b_lo = 0
    while below + counts[b_lo] <= lo:
        below += counts[b_lo]
        b_lo += 1
    b_hi = b_lo
    upto = below + counts[b_lo]
    while upto <= hi:
        b_hi += 1
        upto += counts[b_hi]
    vals = np.empty(upto - below)
    m = 0
    for r in range(nrot):
        for k in range(n):
            v = _max_abs(sx, sy, c, s, mode, r, k)
            b = min(int(v * scale), nb - 1)
            if b >= b_lo and b <= b_hi:
                vals[m] = v
                m += 1
    vals.sort()
    return vals[lo - below], vals[hi - below]


def _quantile_linear(n: int, q: float, order_stat: Any) -> float:
    """``np.quantile(x, q)`` (method "linear") of n values, given ``order_stat(lo, hi)``
    returning the sorted values at ranks lo and hi (numpy's index and lerp arithmetic)."""
    virtual = (n - 1) * np.float64(q)
    lo = int(np.floor(virtual))
    hi = min(lo + 1, n - 1)
    lo = min(max(lo, 0), n - 1)
    a, b = order_stat(lo, hi)
    gamma = virtual - np.floor(virtual)
    diff = b - a
    return float(b - diff * (1 - gamma) if gamma >= 0.5 else a + diff * gamma)


@njit(cache=True)
def _bin_index(x, edges, nb):  # pragma: no cover - numba
    """np.histogram's bin of x on ascending ``edges`` (nb bins, last one closed), or -1."""
    if not (x >= edges[0] and x <= edges[nb]):
        return -1
    if x == edges[nb]:
        return nb - 1
    k = int((x - edges[0]) / (edges[1] - edges[0]))
    k = min(max(k, 0), nb - 1)
    while k > 0 and x < edges[k]:
        k -= 1
    while k < nb - 1 and x >= edges[k + 1]:
        k += 1
    return k


@njit(cache=True)
def _slope_hist(sx, sy, c, s, mode, edges, hist):  # pragma: no cover - numba
    """hist[iy, ix] += 1 per symmetrised slope sample, binned as np.histogram2d does
    (searchsorted on the edges, values on the last edge in the last bin)."""
    nb = hist.shape[0]
    n = sx.size
    nrot = c.size if mode == 0 else 1
    nref = 4 if mode == 1 else 1
    for r in range(nrot):
        for q in range(nref):
            fx = -1.0 if (q == 1 or q == 3) else 1.0
            fy = -1.0 if q >= 2 else 1.0
            for k in range(n):
                if mode == 0:
                    x = c[r] * sx[k] - s[r] * sy[k]
                    y = s[r] * sx[k] + c[r] * sy[k]
                else:
                    x = fx * sx[k]
                    y = fy * sy[k]
                ix = _bin_index(x, edges, nb)
                if ix < 0:
                    continue
                iy = _bin_index(y, edges, nb)
                if iy >= 0:
                    hist[iy, ix] += 1.0


def _slope_pdf(hm: Any, sym: int) -> tuple[np.ndarray, float, float]:
    """Histogram density P(s_x, s_y) of the map's slopes (unit integral over the plane).

    Returns the density on bin centres ``[-s_max + (k + 1/2) ds]`` (index [iy, ix]), s_max and
    ds. Slopes from central differences (interior points, NaN-free pairs only). The
    symmetrised samples (16 rotations or 4 reflections) are binned on the fly, never stored.
    """
    h = np.asarray(hm.heights_m, dtype=float)
    if h.shape[0] < 3 or h.shape[1] < 3:
        raise ScatterkitValueError(f"the height map ({h.shape}) is too small for slopes")
    sx = (h[1:-1, 2:] - h[1:-1, :-2]) / (2 * hm.pitch_x_m)
    sy = (h[2:, 1:-1] - h[:-2, 1:-1]) / (2 * hm.pitch_y_m)
    ok = np.isfinite(sx) & np.isfinite(sy)
    sx, sy = np.ascontiguousarray(sx[ok]), np.ascontiguousarray(sy[ok])
    if sx.size < 16:
        raise ScatterkitValueError("the height map has fewer than 16 valid slope samples")
    ang = np.arange(16) * (2 * math.pi / 16)
    c, s = np.cos(ang), np.sin(ang)
    n_total = sx.size * (16 if sym == 0 else 4 if sym == 1 else 1)
    # np.quantile of max(|s_x|, |s_y|) over the symmetrised samples; the reflections leave
    # it unchanged, so each value of the mirror case counts 4 times (rank k -> value k // 4)
    rep = 4 if sym == 1 else 1

    def order_stat(lo: int, hi: int) -> tuple[float, float]:
        return _max_abs_order_stats(sx, sy, c, s, 0 if sym == 0 else 1, lo // rep, hi // rep)

    s_max = 1.1 * _quantile_linear(n_total, 0.999, order_stat)
    s_max = max(s_max, 1e-6)
    n_bins = int(np.clip(round(math.sqrt(n_total) / 4), 24, 128))
    ds = 2 * s_max / n_bins
    edges = np.linspace(-s_max, s_max, n_bins + 1)  # as np.histogram2d makes them
    hist = np.zeros((n_bins, n_bins))
    _slope_hist(sx, sy, c, s, sym, edges, hist)
    k = np.array([0.25, 0.5, 0.25])  # smoothed by one bin
    hist = np.apply_along_axis(lambda r: np.convolve(r, k, mode="same"), 0, hist)
    hist = np.apply_along_axis(lambda r: np.convolve(r, k, mode="same"), 1, hist)
    return hist / (n_total * ds * ds), s_max, ds


def _fresnel_lookup(conductor: str, wl: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """F(theta_d) per scene bin on a fine grid of cos(theta_d): (cos grid, (n, nl) values)."""
    cos_grid = np.linspace(0.0, 1.0, 2049)
    if str(conductor).strip().lower() == "perfect":
        return cos_grid, np.ones((cos_grid.size, wl.size))
    from ..materials import Material
    from ..polarization import fresnel_reflectance

    eps = Material.resolve(conductor).index(wl) ** 2
    theta = np.arccos(cos_grid)
    return cos_grid, fresnel_reflectance(theta[:, None], eps[None, :])


@njit(cache=True)
def _pdf_bilinear(pdf, cy, cx):  # pragma: no cover - numba
    """scipy.ndimage.map_coordinates(pdf, [[cy], [cx]], order=1, mode="constant", cval=0)."""
    ny, nx = pdf.shape
    if not (cy >= 0.0 and cy <= ny - 1 and cx >= 0.0 and cx <= nx - 1):
        return 0.0
    iy = min(int(cy), ny - 2) if ny > 1 else 0
    ix = min(int(cx), nx - 2) if nx > 1 else 0
    ty = cy - iy
    tx = cx - ix
    iy1 = min(iy + 1, ny - 1)
    ix1 = min(ix + 1, nx - 1)
    return ((1.0 - ty) * ((1.0 - tx) * pdf[iy, ix] + tx * pdf[iy, ix1])
            + ty * ((1.0 - tx) * pdf[iy1, ix] + tx * pdf[iy1, ix1]))


@njit(cache=True, parallel=True)
def _geometric_cells(pdf, s_max, ds, cos_i, wix, wiy, edges, off, cos_grid, fvals,
                     out):  # pragma: no cover - numba
    """Cell averages of the slope-distribution BRDF, out[t, iv, iu, q] (float32), for the
    incidences (cos_i[t], wix[t], wiy[t]) over sub x sub samples per cell (``off``).

    F(cos theta_d) is np.interp of ``fvals`` on the uniform ``cos_grid`` (same formula)."""
    nth = cos_i.size
    res = edges.size
    sub = off.size
    nl = fvals.shape[1]
    ng = cos_grid.size
    gstep = (cos_grid[ng - 1] - cos_grid[0]) / (ng - 1)
    inv_n = 1.0 / (sub * sub)
    for job in prange(nth * res):
        t = job // res
        iv = job % res
        ci = cos_i[t]
        wx = wix[t]
        wy = wiy[t]
        acc = np.zeros(nl)
        for iu in range(res):
            for q in range(nl):
                acc[q] = 0.0
            for sv in range(sub):
                ey = edges[iv] + off[sv]
                for su in range(sub):
                    ex = edges[iu] + off[su]
                    r2 = ex * ex + ey * ey
                    if not r2 < 1.0:
                        continue
                    ez = math.sqrt(max(1.0 - r2, 0.0))
                    hx = ex + wx
                    hy = ey + wy
                    hz = ez + ci
                    norm = math.sqrt(hx * hx + hy * hy + hz * hz)
                    hx = hx / norm
                    hy = hy / norm
                    hz = hz / norm
                    if not hz > 1e-9:
                        continue
                    cos_d = min(max(wx * hx + wy * hy + ci * hz, 0.0), 1.0)
                    slope_x = -hx / hz
                    slope_y = -hy / hz
                    p = _pdf_bilinear(pdf, (slope_y + s_max) / ds - 0.5,
                                      (slope_x + s_max) / ds - 0.5)
                    if p == 0.0:
                        continue
                    base = p / (4.0 * ci * max(ez, 1e-12) * hz ** 4.0)
                    # np.interp: xp[j] <= x < xp[j + 1], the end node and exact nodes as is
                    j = min(max(int((cos_d - cos_grid[0]) / gstep), 0), ng - 1)
                    while j > 0 and cos_grid[j] > cos_d:
                        j -= 1
                    while j < ng - 1 and cos_grid[j + 1] <= cos_d:
                        j += 1
                    if j == ng - 1 or cos_grid[j] == cos_d:
                        for q in range(nl):
                            acc[q] += base * fvals[j, q]
                    else:
                        dx = cos_d - cos_grid[j]
                        span = cos_grid[j + 1] - cos_grid[j]
                        for q in range(nl):
                            slope = (fvals[j + 1, q] - fvals[j, q]) / span
                            acc[q] += base * (slope * dx + fvals[j, q])
            for q in range(nl):
                out[t, iv, iu, q] = np.float32(acc[q] * inv_n)


def _geometric_grids(pdf: np.ndarray, s_max: float, ds: float, theta: np.ndarray, phi: float,
                     res: int, fres: tuple[np.ndarray, np.ndarray],
                     sub: int = 4) -> np.ndarray:
    """Cell averages of the slope-distribution BRDF for the incidences ``theta`` at azimuth
    ``phi``: (n_theta, res, res, nl) float32, each cell the mean over sub x sub samples."""
    cos_grid, fvals = fres
    cell = 2.0 / res
    off = (np.arange(sub) + 0.5) / sub * cell
    edges = -1.0 + np.arange(res) * cell
    theta = [float(t) for t in np.atleast_1d(theta)]
    cos_i = np.array([math.cos(t) for t in theta])
    wix = np.array([math.sin(t) * math.cos(phi) for t in theta])
    wiy = np.array([math.sin(t) * math.sin(phi) for t in theta])
    out = np.empty((len(theta), res, res, fvals.shape[1]), np.float32)
    _geometric_cells(np.ascontiguousarray(pdf, dtype=np.float64), float(s_max), float(ds),
                     cos_i, wix, wiy, edges, off, np.ascontiguousarray(cos_grid, np.float64),
                     np.ascontiguousarray(fvals, np.float64), out)
    return out


def _load_geometric(spec: Any, tables: list[Path], sym: int, wl: np.ndarray,
                    label: str) -> _Material:
    from ..heightmap import HeightMap

    infos = [load_table_info(p) for p in tables]
    surface = getattr(spec, "surface", None)
    if surface is None and infos and infos[0].surface_file:
        surface = infos[0].surface_file
    if surface is None:
        raise ScatterkitValueError(f"{label}: mode 'geometric' needs a surface (height map)")
    if not isinstance(surface, HeightMap):
        from scatterkit.data_formats import read

        kw = {}
        if getattr(spec, "surface_z_unit", None) is not None:
            kw["z_unit"] = spec.surface_z_unit
        if getattr(spec, "surface_pitch", None) is not None:
            kw["pitch"] = spec.surface_pitch
        surface = read(Path(surface), **kw)
    conductor = getattr(spec, "conductor", None) or (infos[0].material if infos else None)
    if not conductor:
        raise ScatterkitValueError(f"{label}: mode 'geometric' needs a conductor material")
    res = int(getattr(spec, "resolution", None) or (infos[0].resolution if infos
                                                     else GEOMETRIC_RESOLUTION))
    pdf, s_max, ds = _slope_pdf(surface, sym)
    fres = _fresnel_lookup(str(conductor), wl)
    theta = np.radians(np.asarray(GEOMETRIC_THETA_DEG))
    phis = {0: [0.0], 1: [0.0, math.pi / 2], 2: [k * math.pi / 2 for k in range(4)]}[sym]
    grids = [_geometric_grids(pdf, s_max, ds, theta, phi, res, fres)[:, None]  # one ratio
             for phi in phis]
    return _Material(mode=1, symmetry=sym, res=res, theta=theta, ratio=np.array([0.0]),
                     phis=phis, grids=grids, delta=np.zeros((theta.size, 1), bool),
                     spec=np.zeros((theta.size, 1, wl.size)))


# -- sampling tables --------------------------------------------------------------------------
@njit(cache=True)
def _node_tables(grid, inside, pmf, cdf_u, cdf_v):  # pragma: no cover - numba
    """Sampling tables of one node from its (res * res, nl) grid, written in place.

    Cell weights q = (m + box_3x3 m) / 2 with m the mean over bins (the inside of the unit
    disk where the node is empty), normalised; ``cdf_v`` (res,) float64 is the marginal CDF
    over the rows, ``cdf_u`` (res * res,) the conditional CDF along u within each row (as
    stored: float32) and ``pmf`` (res * res,) the probability with which :func:`dif_sample`
    then picks each cell, ``(cdf_v[iv] - cdf_v[iv-1]) (cdf_u[iu] - cdf_u[iu-1])`` from the
    stored values, so that :func:`dif_pdf` is exactly the sampled density. Returns the mean
    over bins of ``sum m`` (times h^2: the hemispherical integral of the grid).
    """
    res = inside.shape[0]
    nl = grid.shape[1]
    m = np.zeros((res, res))
    tot_m = 0.0
    for iv in range(res):
        for iu in range(res):
            s = 0.0
            for q in range(nl):
                s += grid[iv * res + iu, q]
            m[iv, iu] = s / nl
            tot_m += m[iv, iu]
    qq = np.zeros((res, res))
    total = 0.0
    for iv in range(res):
        for iu in range(res):
            b = 0.0
            for jv in range(max(iv - 1, 0), min(iv + 2, res)):
                for ju in range(max(iu - 1, 0), min(iu + 2, res)):
                    b += m[jv, ju]
            qq[iv, iu] = 0.5 * m[iv, iu] + 0.5 * (b / 9.0)
            total += qq[iv, iu]
    if not total > 0.0:
        total = 0.0
        for iv in range(res):
            for iu in range(res):
                qq[iv, iu] = 1.0 if inside[iv, iu] else 0.0
                total += qq[iv, iu]
    rows = np.zeros(res)
    for iv in range(res):
        s = 0.0
        for iu in range(res):
            s += qq[iv, iu] / total
        rows[iv] = s
    acc = 0.0
    for iv in range(res):
        acc += rows[iv]
        cdf_v[iv] = acc
    for iv in range(res):
        cdf_v[iv] /= acc
    cdf_v[res - 1] = 1.0
    for iv in range(res):
        dv = cdf_v[iv] - (cdf_v[iv - 1] if iv > 0 else 0.0)
        row = iv * res
        acc = 0.0
        prev = 0.0
        for iu in range(res):
            acc += qq[iv, iu] / total
            if iu == res - 1:
                c = 1.0
            elif rows[iv] > 0.0:
                c = acc / rows[iv]
            else:
                c = (iu + 1.0) / res
            cdf_u[row + iu] = c
            cur = np.float64(cdf_u[row + iu])  # the stored (rounded) value
            pmf[row + iu] = dv * (cur - prev)
            prev = cur
    return tot_m * (2.0 / res) ** 2


def _sampling_tables(grid: np.ndarray, inside: np.ndarray) -> tuple[np.ndarray, ...]:
    """pmf, conditional u-CDF, marginal v-CDF and hemispherical integral of each node.

    ``grid`` (nth, nr, res, res, nl). Returns pmf (nth, nr, res, res) float32, cdf_u (same),
    cdf_v (nth, nr, res) float64 and diffuse (nth, nr) = mean over bins of sum f h^2
    (:func:`_node_tables` per node).
    """
    nth, nr, res = grid.shape[:3]
    nl = grid.shape[-1]
    pmf = np.empty((nth, nr, res * res), np.float32)
    cdf_u = np.empty((nth, nr, res * res), np.float32)
    cdf_v = np.empty((nth, nr, res))
    diffuse = np.empty((nth, nr))
    ins = np.ascontiguousarray(inside, dtype=np.bool_)
    for i in range(nth):
        for j in range(nr):
            node = np.ascontiguousarray(grid[i, j], dtype=np.float32).reshape(res * res, nl)
            diffuse[i, j] = _node_tables(node, ins, pmf[i, j], cdf_u[i, j], cdf_v[i, j])
    return (pmf.reshape(nth, nr, res, res), cdf_u.reshape(nth, nr, res, res), cdf_v,
            diffuse)


def _attr(spec: Any, name: str, default: Any = None) -> Any:
    return getattr(spec, name, default)


def build_stack(materials: list[Any], sampling: Any) -> DiffractiveStack:
    """Load, resample, split and concatenate every diffractive material of a scene.

    Parameters
    ----------
    materials : list
        One object per diffractive material, in the order of the material index ``d`` the
        kernels take, with attributes ``tables`` (tuple of paths), ``symmetry``
        (``"isotropic"`` | ``"mirror"`` | ``"none"``), ``mode`` (``"wave"`` |
        ``"geometric"``), ``surface`` (a :class:`scatterkit.HeightMap` or a path; geometric
        mode only), ``conductor`` (a :meth:`scatterkit.materials.Material.resolve` name or
        ``"perfect"``; geometric mode, default the table's material) and optionally
        ``surface_z_unit``, ``surface_pitch`` (read options of the surface file), ``name``
        and ``resolution`` (geometric mode without tables; default 64). Missing attributes
        take these defaults (duck typing: ``scene.DiffractiveSpec`` or any simple object).
    sampling : scatterkit.spectra.SpectralSampling
        The scene's wavelength bins; every table is resampled onto ``sampling.wavelengths_m``.

    Returns
    -------
    DiffractiveStack
        Also valid (empty) for an empty list.

    Raises
    ------
    TableError
        A table is missing or not a scatterkit table, the tables of one material disagree in
        their grids or azimuths, or the scene's wavelengths lie outside a table's range.
    ScatterkitValueError
        Unknown ``symmetry`` or ``mode``, no tables in wave mode, no surface or conductor in
        geometric mode, an isotropic material with more than one table.
    """
    wl = np.asarray(sampling.wavelengths_m, dtype=np.float64)
    mats: list[_Material] = []
    for d, spec in enumerate(materials):
        label = f"diffractive material {_attr(spec, 'name', None) or d!r}"
        sym_name = str(_attr(spec, "symmetry", "isotropic") or "isotropic")
        mode_name = str(_attr(spec, "mode", "wave") or "wave")
        if sym_name not in _SYMMETRIES:
            raise ScatterkitValueError(f"{label}: symmetry must be one of "
                                       f"{tuple(_SYMMETRIES)}, got {sym_name!r}")
        if mode_name not in _MODES:
            raise ScatterkitValueError(f"{label}: mode must be 'wave' or 'geometric', got "
                                       f"{mode_name!r}")
        sym = _SYMMETRIES[sym_name]
        tables = [Path(p) for p in (_attr(spec, "tables", ()) or ())]
        if _MODES[mode_name] == 0:
            if not tables:
                raise ScatterkitValueError(f"{label}: mode 'wave' needs at least one table")
            if sym == 0 and len(tables) > 1:
                raise ScatterkitValueError(
                    f"{label}: symmetry 'isotropic' takes one table, got {len(tables)}; use "
                    "'mirror' or 'none' for tables at several azimuths")
            mats.append(_load_wave(spec, tables, sym, wl, label))
        else:
            mats.append(_load_geometric(spec, tables, sym, wl, label))
    return _assemble(mats, wl)


def _assemble(mats: list[_Material], wl: np.ndarray) -> DiffractiveStack:
    nl = wl.size
    i32, i64, f64 = np.int32, np.int64, np.float64
    n_mat = len(mats)
    mat = {k: np.zeros(n_mat, i32) for k in ("mode", "sym", "res", "tab0", "ntab", "th0",
                                             "nth", "r0", "nr")}
    mat_node0 = np.zeros(n_mat, i64)
    thetas, ratios, deltas, specs = [], [], [], []
    tab_phi, tab_node0 = [], []
    # layout: every grid node gets its cells, except that a node equal to the same (theta,
    # ratio) node of an earlier azimuth table of its material (e.g. normal incidence) shares
    # that node's cells and rows -- the kernels only go through node_cell0 / node_row0
    owner: list[tuple[int, int, int, int, int]] = []   # per grid node: (d, t, i, j, first)
    cell0: list[int] = []
    row0: list[int] = []
    n_th = n_r = n_mnode = n_tab = n_node = n_cell = n_row = 0
    for d, m in enumerate(mats):
        nth, nr, res = m.theta.size, m.ratio.size, m.res
        for key, val in (("mode", m.mode), ("sym", m.symmetry), ("res", res), ("tab0", n_tab),
                         ("ntab", len(m.phis)), ("th0", n_th), ("nth", nth), ("r0", n_r),
                         ("nr", nr)):
            mat[key][d] = val
        mat_node0[d] = n_mnode
        thetas.append(m.theta)
        ratios.append(np.log(np.maximum(m.ratio, RATIO_FLOOR)))
        deltas.append(m.delta.reshape(-1))
        specs.append(m.spec.reshape(-1, nl))
        n_th += nth
        n_r += nr
        n_mnode += nth * nr
        first_node = n_node
        for t, (phi, grid) in enumerate(zip(m.phis, m.grids, strict=True)):
            tab_phi.append(phi)
            tab_node0.append(n_node)
            for i in range(nth):
                for j in range(nr):
                    same = -1
                    for t2 in range(t):
                        if np.array_equal(grid[i, j], m.grids[t2][i, j]):
                            same = first_node + (t2 * nth + i) * nr + j
                            break
                    if same >= 0:
                        owner.append((d, t, i, j, same))
                        cell0.append(cell0[same])
                        row0.append(row0[same])
                    else:
                        owner.append((d, t, i, j, -1))
                        cell0.append(n_cell)
                        row0.append(n_row)
                        n_cell += res * res
                        n_row += res
                    n_node += 1
            n_tab += 1

    brdf = np.empty((n_cell, nl), np.float32)
    pmf = np.empty(n_cell, np.float32)
    cdf_u = np.empty(n_cell, np.float32)
    cdf_v = np.empty(n_row, f64)
    node_diff = np.empty(n_node, f64)
    insides: dict[int, np.ndarray] = {}
    for k, (d, t, i, j, same) in enumerate(owner):
        if same >= 0:
            node_diff[k] = node_diff[same]
            continue
        res = mats[d].res
        if res not in insides:
            uu, vv = _cell_centres(res)
            insides[res] = np.ascontiguousarray(uu * uu + vv * vv < 1.0)
        c0, r0, nc = cell0[k], row0[k], res * res
        brdf[c0:c0 + nc] = mats[d].grids[t][i, j].reshape(nc, nl)
        node_diff[k] = _node_tables(brdf[c0:c0 + nc], insides[res], pmf[c0:c0 + nc],
                                    cdf_u[c0:c0 + nc], cdf_v[r0:r0 + res])

    def cat(parts: list[np.ndarray], dtype: Any, shape: tuple[int, ...] = (0,)) -> np.ndarray:
        if not parts:
            return np.zeros(shape, dtype)
        return np.ascontiguousarray(np.concatenate(parts), dtype=dtype)

    theta = cat(thetas, f64)
    spec = cat(specs, f64, (0, nl))
    phis = np.asarray(tab_phi, f64)
    return DiffractiveStack(
        wavelengths_m=np.array(wl, f64),  # a writable copy: one numba type for all arrays
        mat_mode=mat["mode"], mat_symmetry=mat["sym"], mat_res=mat["res"],
        mat_tab0=mat["tab0"], mat_ntab=mat["ntab"], mat_th0=mat["th0"], mat_nth=mat["nth"],
        mat_r0=mat["r0"], mat_nr=mat["nr"], mat_node0=mat_node0,
        theta_rad=theta, sin_theta=np.sin(theta), log_ratio=cat(ratios, f64),
        node_delta=cat(deltas, np.uint8), spec=spec,
        spec_mean=np.ascontiguousarray(spec.mean(axis=1) if nl else np.zeros(len(spec))),
        tab_phi=phis, tab_cos=np.cos(phis), tab_sin=np.sin(phis),
        tab_node0=np.asarray(tab_node0, i64), node_cell0=np.asarray(cell0, i64),
        node_row0=np.asarray(row0, i64), node_diffuse=node_diff,
        brdf=brdf, pmf=pmf, cdf_u=cdf_u, cdf_v=cdf_v,
    )


# -- numba kernels ----------------------------------------------------------------------------
# The public kernels take the stack; the helpers take only the arrays they need (passing the
# whole 28-array tuple into a non-inlined call costs ~0.3 us, more than the work itself).
@njit(cache=True)
def _bracket(grid, off, n, x):  # pragma: no cover - numba
    """Index i and weight w of x between grid[off+i] and grid[off+i+1] (clamped)."""
    if n <= 1 or x <= grid[off]:
        return 0, 0.0
    if x >= grid[off + n - 1]:
        return n - 2, 1.0
    lo = 0
    hi = n - 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if grid[off + mid] <= x:
            lo = mid
        else:
            hi = mid
    return lo, (x - grid[off + lo]) / (grid[off + lo + 1] - grid[off + lo])


@njit(cache=True)
def _frame(sym, ct, st, wix, wiy):  # pragma: no cover - numba
    """(c, s, sx, sy): the table frame is x' = sx (c x - s y), y' = sy (s x + c y).

    ``ct``, ``st``: cos/sin of the azimuth of the (single) table of an isotropic material.
    """
    if sym == 0:
        r = math.sqrt(wix * wix + wiy * wiy)
        if r < 1e-12:
            return 1.0, 0.0, 1.0, 1.0
        cw = wix / r
        sw = wiy / r
        # rotate wi onto the table's azimuth: by phi_t - phi_wi
        return ct * cw + st * sw, st * cw - ct * sw, 1.0, 1.0
    if sym == 1:
        return 1.0, 0.0, (-1.0 if wix < 0.0 else 1.0), (-1.0 if wiy < 0.0 else 1.0)
    return 1.0, 0.0, 1.0, 1.0


@njit(cache=True)
def _tables(tab_phi, t0, n, sym, wix, wiy):  # pragma: no cover - numba
    """The (up to two) azimuth tables for a wi already in the table frame, with weights."""
    if n == 1:
        return t0, 1.0, t0, 0.0
    phi = math.atan2(wiy, wix)
    if sym == 2:
        two_pi = 2.0 * math.pi
        if phi < 0.0:
            phi += two_pi
        k = n - 1
        for j in range(n):
            if tab_phi[t0 + j] <= phi:
                k = j
        a = tab_phi[t0 + k]
        if a > phi:
            a -= two_pi
        k2 = (k + 1) % n
        b = tab_phi[t0 + k2]
        if b <= a:
            b += two_pi
        if b <= phi:  # numerically at the wrap
            return t0 + k, 1.0, t0 + k2, 0.0
        w = (phi - a) / (b - a)
        return t0 + k, 1.0 - w, t0 + k2, w
    i, w = _bracket(tab_phi, t0, n, phi)
    return t0 + i, 1.0 - w, t0 + i + 1, w


@njit(cache=True)
def _accum_node(brdf, cell0, res, ex, ey, w, out):  # pragma: no cover - numba
    """out += w * bilinear BRDF of one grid node at direction cosines (ex, ey)."""
    nl = out.shape[0]
    h = 2.0 / res
    px = (ex + 1.0) / h - 0.5
    py = (ey + 1.0) / h - 0.5
    if px <= -1.0 or py <= -1.0 or px >= res or py >= res:
        return
    ix = math.floor(px)
    iy = math.floor(py)
    fx = px - ix
    fy = py - iy
    for dy in range(2):
        jy = iy + dy
        if jy < 0 or jy >= res:
            continue
        wy = fy if dy == 1 else 1.0 - fy
        for dx in range(2):
            jx = ix + dx
            if jx < 0 or jx >= res:
                continue
            ww = w * wy * (fx if dx == 1 else 1.0 - fx)
            if ww == 0.0:
                continue
            row = cell0 + jy * res + jx
            for q in range(nl):
                out[q] += ww * brdf[row, q]


@njit(cache=True)
def _eval_core(brdf, node_cell0, tab_node0, tab_phi, tab_cos, tab_sin, theta_rad, sin_theta,
               log_ratio, sym, t0, ntab, th0, nth, r0, nr, res, wix, wiy, theta, lr, wox, woy,
               out):  # pragma: no cover - numba
    """out += BRDF for wi, wo in the table frame (azimuth tables blended, theta and ratio
    interpolated, each node looked up at the same surface frequency)."""
    ta, wa, tb, wb = _tables(tab_phi, t0, ntab, sym, wix, wiy)
    i, wth = _bracket(theta_rad, th0, nth, theta)
    j, wr = _bracket(log_ratio, r0, nr, lr)
    for p in range(2):
        t = ta if p == 0 else tb
        wt = wa if p == 0 else wb
        if wt == 0.0:
            continue
        ct = tab_cos[t]
        st = tab_sin[t]
        for a in range(2):
            w_a = wth if a == 1 else 1.0 - wth
            if w_a == 0.0:
                continue
            sk = sin_theta[th0 + i + a]
            ex = wox + wix - sk * ct
            ey = woy + wiy - sk * st
            for b in range(2):
                w_b = wr if b == 1 else 1.0 - wr
                if w_b == 0.0:
                    continue
                node = tab_node0[t] + (i + a) * nr + (j + b)
                _accum_node(brdf, node_cell0[node], res, ex, ey, wt * w_a * w_b, out)


@njit(cache=True)
def _spec_core(theta_rad, log_ratio, node_delta, spec, spec_mean, th0, nth, r0, nr, m0, theta,
               lr, out, fill):  # pragma: no cover - numba
    """Interpolated delta reflectance: its mean over the bins, whether any node is split,
    and (``fill``) the per-bin values written into ``out``."""
    if fill:
        for q in range(out.shape[0]):
            out[q] = 0.0
    i, wth = _bracket(theta_rad, th0, nth, theta)
    j, wr = _bracket(log_ratio, r0, nr, lr)
    mean = 0.0
    hit = False
    for a in range(2):
        w_a = wth if a == 1 else 1.0 - wth
        for b in range(2):
            w = w_a * (wr if b == 1 else 1.0 - wr)
            if w == 0.0:
                continue
            m = m0 + (i + a) * nr + (j + b)
            if node_delta[m] == 0:
                continue
            hit = True
            mean += w * spec_mean[m]
            if fill:
                for q in range(out.shape[0]):
                    out[q] += w * spec[m, q]
    return mean, hit


@njit(cache=True)
def _lobe_mean(tab_phi, tab_node0, node_diffuse, theta_rad, log_ratio, sym, t0, ntab, th0, nth,
               r0, nr, wix, wiy, theta, lr):  # pragma: no cover - numba
    """Interpolated mean-over-bins hemispherical integral of the stored grids."""
    ta, wa, tb, wb = _tables(tab_phi, t0, ntab, sym, wix, wiy)
    i, wth = _bracket(theta_rad, th0, nth, theta)
    j, wr = _bracket(log_ratio, r0, nr, lr)
    total = 0.0
    for p in range(2):
        t = ta if p == 0 else tb
        wt = wa if p == 0 else wb
        if wt == 0.0:
            continue
        for a in range(2):
            w_a = wth if a == 1 else 1.0 - wth
            if w_a == 0.0:
                continue
            for b in range(2):
                w = wt * w_a * (wr if b == 1 else 1.0 - wr)
                if w != 0.0:
                    total += w * node_diffuse[tab_node0[t] + (i + a) * nr + (j + b)]
    return total


@njit(cache=True)
def _nearest(tab_phi, tab_cos, tab_sin, tab_node0, theta_rad, sin_theta, log_ratio, sym, t0,
             ntab, th0, nth, r0, nr, wix, wiy, theta, lr):  # pragma: no cover - numba
    """Grid node used for sampling (nearest in azimuth, theta and log ratio) and the shift
    (wi_perp - wi_node_perp) from a direction to its lookup point in that node."""
    ta, wa, tb, wb = _tables(tab_phi, t0, ntab, sym, wix, wiy)
    t = ta if wa >= wb else tb
    i, wth = _bracket(theta_rad, th0, nth, theta)
    j, wr = _bracket(log_ratio, r0, nr, lr)
    if wth > 0.5:
        i += 1
    if wr > 0.5:
        j += 1
    sk = sin_theta[th0 + i]
    return tab_node0[t] + i * nr + j, wix - sk * tab_cos[t], wiy - sk * tab_sin[t]


@njit(cache=True)
def _grid_density(pmf, cell0, res, ex, ey):  # pragma: no cover - numba
    """Density (per unit u v area) of a node's cell distribution at (ex, ey)."""
    h = 2.0 / res
    ix = math.floor((ex + 1.0) / h)
    iy = math.floor((ey + 1.0) / h)
    if ix < 0 or iy < 0 or ix >= res or iy >= res:
        return 0.0
    return pmf[cell0 + iy * res + ix] / (h * h)


@njit(cache=True)
def _pick(cdf, off, n, r):  # pragma: no cover - numba
    """First k with cdf[off+k] > r (binary search) and the offset of r inside that bin."""
    lo = 0
    hi = n - 1
    while lo < hi:
        mid = (lo + hi) // 2
        if cdf[off + mid] > r:
            hi = mid
        else:
            lo = mid + 1
    c0 = cdf[off + lo - 1] if lo > 0 else 0.0
    width = cdf[off + lo] - c0
    frac = (r - c0) / width if width > 0.0 else 0.5
    return lo, min(max(frac, 0.0), 1.0)


@njit(cache=True)
def _theta(cos_theta):  # pragma: no cover - numba
    return math.acos(min(1.0, max(-1.0, cos_theta)))


@njit(cache=True)
def _log_ratio(ratio):  # pragma: no cover - numba
    if not ratio > RATIO_FLOOR:  # also NaN
        return math.log(RATIO_FLOOR)
    return math.log(ratio)


@njit(cache=True)
def dif_eval(stack, d, wix, wiy, wiz, wox, woy, woz, ratio, out):  # pragma: no cover - numba
    """BRDF of diffractive material ``d`` per scene bin, the delta part excluded where split.

    Parameters
    ----------
    stack : DiffractiveStack
    d : int
        Material index in the stack.
    wix, wiy, wiz : float
        Unit vector toward the (virtual) source centre, local frame (x = map x, z = normal).
    wox, woy, woz : float
        Unit vector toward the viewer, local frame.
    ratio : float
        :math:`\\rho/s` of the (virtual) source seen from the vertex.
    out : (n_lambda,) float64 ndarray
        Receives f in 1/sr (0 below either horizon).
    """
    for q in range(out.shape[0]):
        out[q] = 0.0
    if wiz <= 0.0 or woz <= 0.0:
        return
    sym = stack.mat_symmetry[d]
    t0 = stack.mat_tab0[d]
    c, s, sx, sy = _frame(sym, stack.tab_cos[t0], stack.tab_sin[t0], wix, wiy)
    _eval_core(stack.brdf, stack.node_cell0, stack.tab_node0, stack.tab_phi, stack.tab_cos,
               stack.tab_sin, stack.theta_rad, stack.sin_theta, stack.log_ratio, sym, t0,
               stack.mat_ntab[d], stack.mat_th0[d], stack.mat_nth[d], stack.mat_r0[d],
               stack.mat_nr[d], stack.mat_res[d], sx * (c * wix - s * wiy),
               sy * (s * wix + c * wiy), _theta(wiz), _log_ratio(ratio),
               sx * (c * wox - s * woy), sy * (s * wox + c * woy), out)


@njit(cache=True)
def dif_specular(stack, d, cos_theta_i, ratio, out):  # pragma: no cover - numba
    """Reflectance of the coherent (mirror-delta) part per bin.

    Parameters
    ----------
    stack : DiffractiveStack
    d : int
        Material index.
    cos_theta_i : float
        Cosine of the incidence angle.
    ratio : float
        :math:`\\rho/s` of the source.
    out : (n_lambda,) float64 ndarray
        Receives the delta reflectance (dimensionless), the split nodes' ``albedo_specular``
        weighted by their interpolation weights; 0 where no node is split.

    Returns
    -------
    bool
        False (and ``out`` = 0) where the table resolves the peak at this incidence and ratio
        (the peak is then inside :func:`dif_eval`), and always in geometric mode.
    """
    if cos_theta_i <= 0.0:
        for q in range(out.shape[0]):
            out[q] = 0.0
        return False
    _, hit = _spec_core(stack.theta_rad, stack.log_ratio, stack.node_delta, stack.spec,
                        stack.spec_mean, stack.mat_th0[d], stack.mat_nth[d], stack.mat_r0[d],
                        stack.mat_nr[d], stack.mat_node0[d], _theta(cos_theta_i),
                        _log_ratio(ratio), out, True)
    return hit


@njit(cache=True)
def dif_sample(stack, d, wix, wiy, wiz, ratio, r1, r2, r3, weight_out):  # pragma: no cover
    """Sample an outgoing direction of material ``d`` for light arriving from ``wi``.

    Parameters
    ----------
    stack : DiffractiveStack
    d : int
        Material index.
    wix, wiy, wiz : float
        Unit vector toward the source centre, local frame.
    ratio : float
        :math:`\\rho/s` of the source.
    r1, r2, r3 : float
        Independent uniform numbers in [0, 1).
    weight_out : (n_lambda,) float64 ndarray
        Receives :math:`f\\cos\\theta_o/\\text{pdf}` per bin, or :math:`R_\\delta/P_\\delta` for
        the delta; 0 when nothing is sampled.

    Returns
    -------
    wox, woy, woz : float
        The sampled direction (local frame); ``woz <= 0`` when nothing is sampled (below the
        horizon, or a material that reflects nothing).
    is_delta : bool
        True for the mirror delta (the coherent part; wo is the mirror of wi).
    """
    nl = weight_out.shape[0]
    for q in range(nl):
        weight_out[q] = 0.0
    if wiz <= 0.0:
        return 0.0, 0.0, -1.0, False
    sym = stack.mat_symmetry[d]
    t0 = stack.mat_tab0[d]
    ntab = stack.mat_ntab[d]
    th0 = stack.mat_th0[d]
    nth = stack.mat_nth[d]
    r0 = stack.mat_r0[d]
    nr = stack.mat_nr[d]
    res = stack.mat_res[d]
    c, s, sx, sy = _frame(sym, stack.tab_cos[t0], stack.tab_sin[t0], wix, wiy)
    ix_ = sx * (c * wix - s * wiy)
    iy_ = sy * (s * wix + c * wiy)
    theta = _theta(wiz)
    lr = _log_ratio(ratio)
    # the delta, with probability mean(R_delta) / (mean(R_delta) + mean(lobe integral))
    r_mean, hit = _spec_core(stack.theta_rad, stack.log_ratio, stack.node_delta, stack.spec,
                             stack.spec_mean, th0, nth, r0, nr, stack.mat_node0[d], theta, lr,
                             weight_out, False)
    p_spec = 0.0
    if hit and r_mean > 0.0:
        lobe = _lobe_mean(stack.tab_phi, stack.tab_node0, stack.node_diffuse, stack.theta_rad,
                          stack.log_ratio, sym, t0, ntab, th0, nth, r0, nr, ix_, iy_, theta, lr)
        p_spec = r_mean / (r_mean + lobe)
    if p_spec > 0.0 and r3 < p_spec:
        _spec_core(stack.theta_rad, stack.log_ratio, stack.node_delta, stack.spec,
                   stack.spec_mean, th0, nth, r0, nr, stack.mat_node0[d], theta, lr,
                   weight_out, True)
        for q in range(nl):
            weight_out[q] /= p_spec
        return -wix, -wiy, wiz, True
    if p_spec >= 1.0:
        return 0.0, 0.0, -1.0, False
    r3 = (r3 - p_spec) / (1.0 - p_spec)
    node, shx, shy = _nearest(stack.tab_phi, stack.tab_cos, stack.tab_sin, stack.tab_node0,
                              stack.theta_rad, stack.sin_theta, stack.log_ratio, sym, t0, ntab,
                              th0, nth, r0, nr, ix_, iy_, theta, lr)
    cell0 = stack.node_cell0[node]
    if r3 < DEFENSIVE_FRACTION:  # cosine-weighted: uniform on the (u, v) disk
        rad = math.sqrt(r1)
        ang = 2.0 * math.pi * r2
        ex = rad * math.cos(ang)
        ey = rad * math.sin(ang)
    else:  # the node's cells: row from the marginal, column from the conditional
        h = 2.0 / res
        iv, fv = _pick(stack.cdf_v, stack.node_row0[node], res, r1)
        iu, fu = _pick(stack.cdf_u, cell0 + iv * res, res, r2)
        ex = -1.0 + (iu + fu) * h - shx
        ey = -1.0 + (iv + fv) * h - shy
    r2e = ex * ex + ey * ey
    if r2e >= 1.0:
        return 0.0, 0.0, -1.0, False
    ez = math.sqrt(1.0 - r2e)
    pdf = (1.0 - p_spec) * ((1.0 - DEFENSIVE_FRACTION)
                            * _grid_density(stack.pmf, cell0, res, ex + shx, ey + shy)
                            + DEFENSIVE_FRACTION / math.pi)
    _eval_core(stack.brdf, stack.node_cell0, stack.tab_node0, stack.tab_phi, stack.tab_cos,
               stack.tab_sin, stack.theta_rad, stack.sin_theta, stack.log_ratio, sym, t0, ntab,
               th0, nth, r0, nr, res, ix_, iy_, theta, lr, ex, ey, weight_out)
    for q in range(nl):
        weight_out[q] /= pdf
    # back to the local frame: x = c (sx x') + s (sy y'), y = -s (sx x') + c (sy y')
    xs = sx * ex
    ys = sy * ey
    return c * xs + s * ys, -s * xs + c * ys, ez, False


@njit(cache=True)
def dif_pdf(stack, d, wix, wiy, wiz, wox, woy, woz, ratio):  # pragma: no cover - numba
    """Solid-angle pdf with which :func:`dif_sample` draws the non-delta direction ``wo``.

    Includes the probability of not choosing the delta; 0 below either horizon. For
    multiple importance sampling against light sampling.

    Returns
    -------
    float
        pdf in 1/sr.
    """
    if wiz <= 0.0 or woz <= 0.0:
        return 0.0
    sym = stack.mat_symmetry[d]
    t0 = stack.mat_tab0[d]
    ntab = stack.mat_ntab[d]
    th0 = stack.mat_th0[d]
    nth = stack.mat_nth[d]
    r0 = stack.mat_r0[d]
    nr = stack.mat_nr[d]
    c, s, sx, sy = _frame(sym, stack.tab_cos[t0], stack.tab_sin[t0], wix, wiy)
    ix_ = sx * (c * wix - s * wiy)
    iy_ = sy * (s * wix + c * wiy)
    theta = _theta(wiz)
    lr = _log_ratio(ratio)
    r_mean, hit = _spec_core(stack.theta_rad, stack.log_ratio, stack.node_delta, stack.spec,
                             stack.spec_mean, th0, nth, r0, nr, stack.mat_node0[d], theta, lr,
                             stack.spec_mean, False)  # (out unused: not filled)
    p_spec = 0.0
    if hit and r_mean > 0.0:
        lobe = _lobe_mean(stack.tab_phi, stack.tab_node0, stack.node_diffuse, stack.theta_rad,
                          stack.log_ratio, sym, t0, ntab, th0, nth, r0, nr, ix_, iy_, theta, lr)
        p_spec = r_mean / (r_mean + lobe)
    node, shx, shy = _nearest(stack.tab_phi, stack.tab_cos, stack.tab_sin, stack.tab_node0,
                              stack.theta_rad, stack.sin_theta, stack.log_ratio, sym, t0, ntab,
                              th0, nth, r0, nr, ix_, iy_, theta, lr)
    ex = sx * (c * wox - s * woy)
    ey = sy * (s * wox + c * woy)
    grid = _grid_density(stack.pmf, stack.node_cell0[node], stack.mat_res[d], ex + shx,
                         ey + shy)
    return (1.0 - p_spec) * ((1.0 - DEFENSIVE_FRACTION) * grid
                             + DEFENSIVE_FRACTION / math.pi) * woz
