"""Tests of the diffractive materials of the path tracer (scatterkit.render.diffractive).

Small tables are made on the fly (resolution 32, 4 incidences, 3 source ratios, 4 wavelengths,
64 x 64 synthetic maps) once per module. The checks are physical: the hemispherical integral
of f cos plus the delta reflectance never exceeds the table's albedo and equals it where the
table's own grid sum does (both sides of the delta-split criterion), the split takes the peak
out of its footprint only, without adding light or widening a streak through it, the sampler
is unbiased and draws from the pdf it reports, the azimuth symmetries agree where they must,
and the geometric (slope-distribution) mode gives Fresnel for small slopes and the same
anisotropy as the wave table for a brushed map.
"""

from __future__ import annotations

import math
import warnings
from types import SimpleNamespace

import numpy as np
import pytest
from numba import njit

from scatterkit import synth, tables
from scatterkit.errors import SamplingWarning, ScatterkitValueError
from scatterkit.materials import Material
from scatterkit.polarization import fresnel_reflectance
from scatterkit.render import diffractive as dv
from scatterkit.render.diffractive import geometric as dvg
from scatterkit.render.diffractive import peak as dvp
from scatterkit.render.diffractive import tables as dvt
from scatterkit.spectra import SpectralSampling

#: The module builds its BRDF tables once (about 30 CPU-s in all): the full suite only.
pytestmark = pytest.mark.slow

THETAS_DEG = [0.0, 20.0, 40.0, 60.0]
RATIOS = [0.08, 0.15, 0.3]
WL = "450nm:650nm:4"
RES = 32
H = 2.0 / RES


def _make_table(hm, path, thetas_deg, ratios):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SamplingWarning)
        # Church's treatment: the delta split books the coherent peak at the table's
        # albedo_specular, which is the lobe's coherent energy only where nothing rescales the
        # lobe; the "auto" treatment's energy compensation scales the whole non-first-order
        # part, the coherent peak included, by nu (0.1-1 % from 1 here) and albedo_specular
        # is not (a known limit, docs/regime-map.md 2b)
        tables.brdf_table(hm, path, theta_i_rad=np.radians(thetas_deg), source_ratio=ratios,
                          wavelengths=WL, resolution=RES, workers=0, polarization="church")
    return path


def _load(path):
    import xarray as xr

    return xr.load_dataset(path, engine="h5netcdf")


def _spec(tables_, symmetry="isotropic", mode="wave", **kw):
    return SimpleNamespace(tables=tuple(tables_), symmetry=symmetry, mode=mode,
                           surface=kw.pop("surface", None), conductor=kw.pop("conductor", None),
                           **kw)


@pytest.fixture(scope="module")
def gauss_map():
    # 12.8 um patch, pitch 0.2 um (the whole hemisphere from 400 nm), rms 30 nm, l = 0.5 um:
    # about half the light in the coherent peak, a diffuse lobe of width ~0.3 in u, v
    return synth.gaussian_random_surface(64, 0.2e-6, 30e-9, 0.5e-6, seed=3)


@pytest.fixture(scope="module")
def wave_table(gauss_map, tmp_path_factory):
    return _make_table(gauss_map, tmp_path_factory.mktemp("dif") / "gauss.nc", THETAS_DEG,
                       RATIOS)


@pytest.fixture(scope="module")
def table_ds(wave_table):
    return _load(wave_table)


@pytest.fixture(scope="module")
def sampling(wave_table):
    info = dv.load_table_info(wave_table)
    return SpectralSampling(info.wavelength_edges_m, info.wavelengths_m)


@pytest.fixture(scope="module")
def stack(wave_table, sampling):
    return dv.build_stack([_spec([wave_table])], sampling)


# -- numba helpers ------------------------------------------------------------------------------
@njit
def _hemi(st, d, wix, wiy, wiz, ratio, n, acc):
    """acc = integral of f cos over the hemisphere (n x n midpoint rule on the (u, v) disk)."""
    nl = acc.shape[0]
    out = np.zeros(nl)
    acc[:] = 0.0
    h = 2.0 / n
    for iy in range(n):
        for ix in range(n):
            ex = -1.0 + (ix + 0.5) * h
            ey = -1.0 + (iy + 0.5) * h
            r2 = ex * ex + ey * ey
            if r2 >= 1.0:
                continue
            dv.dif_eval(st, d, wix, wiy, wiz, ex, ey, math.sqrt(1.0 - r2), ratio, out)
            for k in range(nl):
                acc[k] += out[k] * h * h


@njit
def _moments(st, d, wix, wiy, wiz, ratio, n):
    """Energy, centroid and covariance (in u, v) of the mean-over-bins f cos."""
    out = np.zeros(st.wavelengths_m.shape[0])
    m = np.zeros(6)
    h = 2.0 / n
    for iy in range(n):
        for ix in range(n):
            ex = -1.0 + (ix + 0.5) * h
            ey = -1.0 + (iy + 0.5) * h
            r2 = ex * ex + ey * ey
            if r2 >= 1.0:
                continue
            dv.dif_eval(st, d, wix, wiy, wiz, ex, ey, math.sqrt(1.0 - r2), ratio, out)
            w = out.mean() * h * h
            m[0] += w
            m[1] += w * ex
            m[2] += w * ey
            m[3] += w * ex * ex
            m[4] += w * ey * ey
            m[5] += w * ex * ey
    e = m[0]
    cu, cv = m[1] / e, m[2] / e
    return e, cu, cv, m[3] / e - cu * cu, m[4] / e - cv * cv, m[5] / e - cu * cv


@njit
def _argmax(st, d, wix, wiy, wiz, ratio, n):
    out = np.zeros(st.wavelengths_m.shape[0])
    best, bu, bv = -1.0, 0.0, 0.0
    h = 2.0 / n
    for iy in range(n):
        for ix in range(n):
            ex = -1.0 + (ix + 0.5) * h
            ey = -1.0 + (iy + 0.5) * h
            r2 = ex * ex + ey * ey
            if r2 >= 1.0:
                continue
            dv.dif_eval(st, d, wix, wiy, wiz, ex, ey, math.sqrt(1.0 - r2), ratio, out)
            if out.mean() > best:
                best, bu, bv = out.mean(), ex, ey
    return bu, bv


@njit
def _draw(st, d, wix, wiy, wiz, ratio, n, seed, weights, dirs, kind):
    """n calls of dif_sample; kind 1 = delta, 0 = lobe, -1 = nothing sampled."""
    np.random.seed(seed)  # noqa: NPY002 - numba's generator
    w = np.zeros(st.wavelengths_m.shape[0])
    for i in range(n):
        r1, r2, r3 = np.random.random(), np.random.random(), np.random.random()  # noqa: NPY002
        x, y, z, delta = dv.dif_sample(st, d, wix, wiy, wiz, ratio, r1, r2, r3, w)
        weights[i, :] = w
        dirs[i, 0] = x
        dirs[i, 1] = y
        dirs[i, 2] = z
        kind[i] = 1 if delta else (0 if z > 0.0 else -1)


@njit
def _binned(st, d, wix, wiy, wiz, ratio, nb, sub, prob, energy):
    """Per (u, v) bin of an nb x nb grid: the sampling probability (from dif_pdf) and the
    integral of the mean-over-bins f cos (sub x sub midpoint points per bin)."""
    out = np.zeros(st.wavelengths_m.shape[0])
    n = nb * sub
    h = 2.0 / n
    prob[:, :] = 0.0
    energy[:, :] = 0.0
    for iy in range(n):
        for ix in range(n):
            ex = -1.0 + (ix + 0.5) * h
            ey = -1.0 + (iy + 0.5) * h
            r2 = ex * ex + ey * ey
            if r2 >= 1.0:
                continue
            ez = math.sqrt(1.0 - r2)
            p = dv.dif_pdf(st, d, wix, wiy, wiz, ex, ey, ez, ratio)
            dv.dif_eval(st, d, wix, wiy, wiz, ex, ey, ez, ratio, out)
            prob[iy // sub, ix // sub] += p / ez * h * h
            energy[iy // sub, ix // sub] += out.mean() * h * h


def _wi(theta_deg, phi=0.0):
    t = math.radians(theta_deg)
    return math.sin(t) * math.cos(phi), math.sin(t) * math.sin(phi), math.cos(t)


def _total(st, d, wi, ratio, n=512):
    acc = np.zeros(st.wavelengths_m.size)
    _hemi(st, d, *wi, ratio, n, acc)
    spec = np.zeros(st.wavelengths_m.size)
    split = dv.dif_specular(st, d, wi[2], ratio, spec)
    return acc, spec, split


def _node_grid(st, d, i, j, t=None):
    """The stored (res, res, nl) grid of node (theta i, ratio j) of table t of material d."""
    t = int(st.mat_tab0[d]) if t is None else t
    res = int(st.mat_res[d])
    node = int(st.tab_node0[t]) + i * int(st.mat_nr[d]) + j
    c0 = int(st.node_cell0[node])
    return st.brdf[c0:c0 + res * res].reshape(res, res, -1).astype(float)


def _outside_fractions(res, sub=32):
    """Per cell: the fraction of its bilinear hat function (tent of half-width h around the
    centre, unit integral h^2) and of its own area that lie outside the unit disk."""
    h = 2.0 / res
    c = -1.0 + (np.arange(res) + 0.5) * h
    t = (np.arange(2 * sub) + 0.5) / sub - 1.0          # tent abscissae in units of h
    tent = (1.0 - np.abs(t)) / sub                        # weights, sum 1 per axis
    a = (np.arange(sub) + 0.5) / sub - 0.5                # cell abscissae in units of h
    hat = np.zeros((res, res))
    area = np.zeros((res, res))
    for iv in range(res):
        for iu in range(res):
            if math.hypot(abs(c[iu]) - h, abs(c[iv]) - h) > 1.0 and \
                    math.hypot(c[iu], c[iv]) > 1.0 + 2 * h:
                hat[iv, iu] = area[iv, iu] = 1.0
                continue
            if math.hypot(abs(c[iu]) + h, abs(c[iv]) + h) < 1.0:
                continue
            x, y = c[iu] + t * h, c[iv] + t * h
            out = (x[None, :] ** 2 + y[:, None] ** 2) >= 1.0
            hat[iv, iu] = float(tent @ out @ tent)
            x, y = c[iu] + a * h, c[iv] + a * h
            area[iv, iu] = float(np.mean((x[None, :] ** 2 + y[:, None] ** 2) >= 1.0))
    return hat, area


def _rim_terms(grid):
    """(lost, riemann): the mass of the interpolant beyond the unit circle (exact for the
    bilinear interpolant, which the hemisphere integral drops), and a bound on the error of
    the grid sum as an integral over the disk (the cells' area beyond the circle)."""
    hat, area = _outside_fractions(grid.shape[0])
    cell = (2.0 / grid.shape[0]) ** 2
    return (np.tensordot(hat, grid, axes=([0, 1], [0, 1])) * cell,
            np.tensordot(area, grid, axes=([0, 1], [0, 1])) * cell)


def _kernel_grid_error(ratio, theta, res):
    """|grid sum - 1| of the unit-integral ball kernel (projected ball, semi-axes
    ratio cos(theta) along u and ratio along v) centred on the mirror direction of theta."""
    c = -1.0 + (np.arange(res) + 0.5) * 2.0 / res
    uu, vv = np.meshgrid(c, c)
    a, b = ratio * math.cos(theta), ratio
    q = ((uu + math.sin(theta)) / a) ** 2 + (vv / b) ** 2
    w = 3.0 / (2 * math.pi * a * b) * np.sqrt(np.clip(1.0 - q, 0.0, None))
    return abs(float(w.sum()) * (2.0 / res) ** 2 - 1.0)


# -- table files --------------------------------------------------------------------------------
def test_load_table_info_reads_the_grids(wave_table, table_ds):
    info = dv.load_table_info(wave_table)
    np.testing.assert_allclose(info.theta_i_rad, np.radians(THETAS_DEG))
    np.testing.assert_allclose(info.source_ratio, RATIOS)
    np.testing.assert_allclose(info.wavelengths_m, table_ds.wavelength.values)
    np.testing.assert_allclose(info.wavelength_edges_m, table_ds.wavelength_edges.values)
    assert info.resolution == RES and info.phi_i_rad == 0.0 and info.material == "aluminium"
    assert info.patch_size_m == pytest.approx((12.8e-6, 12.8e-6))
    assert info.covers_wavelengths([500e-9, 600e-9]) and not info.covers_wavelengths([700e-9])
    with pytest.raises(ValueError):  # read-only grids
        info.theta_i_rad[0] = 1.0


def test_bad_table_files_raise_one_line_table_errors(wave_table, table_ds, tmp_path):
    import xarray as xr

    text = tmp_path / "notes.nc"
    text.write_text("not a table\n")
    foreign = tmp_path / "foreign.nc"
    xr.Dataset({"x": ("n", np.arange(3.0))}).to_netcdf(foreign, engine="h5netcdf")
    nan_only = tmp_path / "nan.nc"
    ds = table_ds.copy(deep=True)
    ds["albedo"][:] = np.nan
    ds.to_netcdf(nan_only, engine="h5netcdf")
    for path, words in [(tmp_path / "missing.nc", "does not exist"),
                        (text, "not a readable netCDF-4"),
                        (foreign, "not a scatterkit BRDF table"),
                        (nan_only, "NaN-only")]:
        with pytest.raises(dv.TableError) as err:
            dv.load_table_info(path)
        msg = str(err.value)
        assert words in msg and str(path) in msg and "\n" not in msg
        assert isinstance(err.value, ScatterkitValueError)
    with pytest.raises(dv.TableError, match="not a scatterkit"):
        dv.build_stack([_spec([foreign])], SpectralSampling.from_string(WL))


def test_build_stack_rejects_bad_specs(wave_table, sampling):
    with pytest.raises(dv.TableError, match="not inside the table"):
        dv.build_stack([_spec([wave_table])], SpectralSampling.from_string("400nm:700nm:3"))
    with pytest.raises(ScatterkitValueError, match="isotropic' takes one table"):
        dv.build_stack([_spec([wave_table, wave_table])], sampling)
    with pytest.raises(ScatterkitValueError, match="symmetry"):
        dv.build_stack([_spec([wave_table], symmetry="radial")], sampling)
    with pytest.raises(ScatterkitValueError, match="at least one table"):
        dv.build_stack([_spec([])], sampling)
    with pytest.raises(ScatterkitValueError, match="needs a surface"):
        dv.build_stack([_spec([], mode="geometric", conductor="aluminium")], sampling)
    empty = dv.build_stack([], sampling)
    assert empty.brdf.shape == (0, sampling.size) and empty.mat_mode.size == 0


# -- the delta split -----------------------------------------------------------------------------
def test_delta_split_follows_the_criterion_in_both_regimes(stack):
    delta = stack.node_delta.reshape(len(THETAS_DEG), len(RATIOS)).astype(bool)
    expect = np.array([[r * math.cos(math.radians(t)) < dv.RESOLVED_SEMI_AXIS_CELLS * H
                        for r in RATIOS] for t in THETAS_DEG])
    np.testing.assert_array_equal(delta, expect)
    assert delta.any() and (~delta).any()           # the table exercises both regimes
    assert delta[:, 0].all() and not delta[:, 2].any()
    # the split part is the table's coherent reflectance, and nothing where resolved
    out = np.zeros(stack.wavelengths_m.size)
    assert dv.dif_specular(stack, 0, 1.0, 0.08, out)
    assert not dv.dif_specular(stack, 0, 1.0, 0.3, out) and not out.any()


def _footprint(res, theta_deg, ratio, lam_over_l, phi=0.0):
    uu, vv = dvt._cell_centres(res)
    t = math.radians(theta_deg)
    return dv.peak_footprint(uu, vv, -math.sin(t) * math.cos(phi), -math.sin(t) * math.sin(phi),
                             phi, ratio * math.cos(t), ratio, dv.peak_margin(res, lam_over_l))


def test_split_nodes_remove_the_peak_locally(stack, table_ds):
    """Only the peak's footprint changes; there the cells drop to the level of the cells
    around it (no peak left, no hole), never above the table's values."""
    lam_l = 625e-9 / 12.8e-6
    for i, j in [(0, 0), (1, 0), (2, 1), (3, 0)]:
        raw = np.nan_to_num(table_ds.brdf.values[i, j]).transpose(1, 2, 0)
        grid = _node_grid(stack, 0, i, j)
        foot = _footprint(RES, THETAS_DEG[i], RATIOS[j], lam_l)
        edge = _footprint(RES, THETAS_DEG[i], RATIOS[j], lam_l + H / 3) & ~foot  # one cell out
        assert 8 < foot.sum() < 80 and edge.sum() > 8
        np.testing.assert_array_equal(grid[~foot], raw[~foot].astype(np.float32))
        assert np.all(grid >= 0) and np.all(grid <= raw.astype(np.float32))
        assert raw[foot].max() > 10 * raw[edge].max()                    # the raw peak
        m = grid.mean(axis=-1)
        # no peak left (the diffuse lobe itself peaks at the mirror) ...
        assert m[foot].max() < 2.0 * m[edge].max() and m[foot].max() < 0.1 * raw.max()
        # ... and no hole: nothing below its table value or the lowest cell around
        low = np.minimum(raw[foot], raw[edge].min(axis=0)[None, :]).astype(np.float32)
        assert np.all(grid[foot] >= low)
    # the footprint is the kernel's ellipse plus the margin: at 60 deg it is narrower in u
    foot = _footprint(RES, 60.0, 0.15, lam_l)
    uu, vv = dvt._cell_centres(RES)
    du, dv_ = np.abs(uu[foot] + math.sin(math.radians(60.0))), np.abs(vv[foot])
    assert du.max() < 0.15 * 0.5 + 3 * lam_l and dv_.max() > 0.15 + 2 * lam_l


def _streak_grid(res, mu, along_v, level=1e-3, streak=50.0, peak=3000.0, nl=2):
    """A low floor, a one-cell streak through the mirror cell (along v or u) with a speckled
    level, and a point-sampled peak in the mirror cell."""
    uu, vv = dvt._cell_centres(res)
    iu = int(np.argmin(np.abs(uu[0] - mu)))
    iv = int(np.argmin(np.abs(vv[:, 0])))
    rng = np.random.default_rng(1)
    grid = np.full((res, res, nl), level, np.float32)
    line = (streak * rng.uniform(0.5, 1.5, (res, nl))).astype(np.float32)
    if along_v:
        grid[:, iu] = line
    else:
        grid[iv, :] = line
    grid[iv, iu] += peak
    return grid, iv, iu


@pytest.mark.parametrize("along_v", [True, False])
def test_a_streak_through_the_mirror_is_kept_where_it_is(along_v):
    """The background under the peak follows a streak that crosses the footprint along a row
    or a column (the larger of the two interpolations): the streak keeps its width and level
    and nothing beside it is raised (the quadratic fill spread it over the whole disk)."""
    res, mu = 128, -0.5
    foot = dv.peak_footprint(*dvt._cell_centres(res), mu, 0.0, 0.0, 0.012, 0.012, 0.015)
    grid, iv, iu = _streak_grid(res, mu, along_v)
    raw = grid.copy()
    valid = np.ones((res, res), bool)
    energy = np.array([1e9, 1e9])            # more than the excess: all of it goes
    dvp._remove_peak(grid, valid, foot, energy)
    assert foot.sum() > 8 and np.all(foot.sum(axis=0) <= 5)
    line = grid[:, iu] if along_v else grid[iv, :]
    raw_line = raw[:, iu] if along_v else raw[iv, :]
    k = np.flatnonzero(foot[:, iu] if along_v else foot[iv, :])
    lo, hi = k[0] - 1, k[-1] + 1
    for q in range(2):   # on the streak: its level interpolated along it, the peak gone
        want = np.interp(k, [lo, hi], [raw_line[lo, q], raw_line[hi, q]])
        np.testing.assert_allclose(line[k, q], np.minimum(raw_line[k, q], want), rtol=1e-6)
    off = foot.copy()
    if along_v:
        off[:, iu] = False
    else:
        off[iv, :] = False
    np.testing.assert_array_equal(grid[off], raw[off])       # beside it: unchanged (floor)
    np.testing.assert_array_equal(grid[~foot], raw[~foot])


def test_the_removal_never_adds_and_takes_at_most_what_it_must():
    """removed = min(excess, max(E_spec, E_spec + grid sum - albedo)); every cell stays
    between its background and its table value; what is kept of the excess is a flat layer
    (one cut level), clipped at the brightest cell around the footprint where the grid sum
    exceeds the albedo by more than OVERSAMPLED_FRACTION."""
    res, mu = 64, -0.3
    uu, vv = dvt._cell_centres(res)
    foot = dv.peak_footprint(uu, vv, mu, 0.0, 0.0, 0.0, 0.0, 0.05)
    around = np.zeros_like(foot)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            around |= np.roll(np.roll(foot, dy, axis=0), dx, axis=1)
    around &= ~foot
    valid = np.ones((res, res), bool)
    rng = np.random.default_rng(3)
    base = (1.0 + 0.2 * rng.random((res, res, 3))).astype(np.float32)
    r = np.hypot(uu - mu, vv)
    bump = (400.0 * np.exp(-(r / 0.02) ** 2))[..., None].astype(np.float32)
    grid0 = base + bump
    grid = grid0.copy()
    excess = dvp._remove_peak(grid, valid, foot, np.full(3, 1e9))    # all of it
    floor = grid.copy()                                              # min(f, background)
    assert np.all(excess > 400) and np.all(floor[foot] < 2.0)
    before = grid0.astype(float).sum(axis=(0, 1))
    five = np.full(3, 5.0)
    cases = [(five, None, False), (five, np.full(3, 1e9), False),
             (five, before - 0.01 * before, False),            # 1 % over: the albedo decides
             (five, before - 300.0, True),                     # 6 % over: sampled high
             (np.array([0.0, 5.0, 1e3]), before + np.array([0.0, -50.0, -400.0]),
              np.array([False, False, True]))]
    for spec, albedo, high in cases:
        grid = grid0.copy()
        removed = dvp._remove_peak(grid, valid, foot, spec, albedo)
        want = np.minimum(excess, spec if albedo is None else
                          np.maximum(spec, spec + before - albedo))
        high = np.broadcast_to(high, 3)
        np.testing.assert_allclose(removed[~high], want[~high], rtol=1e-5)
        assert np.all(removed[high] >= want[high] * (1 - 1e-6))
        np.testing.assert_allclose(grid.astype(float).sum(axis=(0, 1)), before - removed,
                                   rtol=1e-6)
        assert np.all(grid <= grid0) and np.all(grid >= floor)
        np.testing.assert_array_equal(grid[~foot], grid0[~foot])
        top = grid0[around].max(axis=0)
        assert np.all(grid[foot][:, high] <= top[high])
        # what is kept of the excess in the cells that were cut is one level per bin
        cut = (grid0 - grid)[foot] > 1e-3
        kept = (grid - floor)[foot]
        for q in np.flatnonzero(~high):
            if cut[:, q].any():
                assert np.ptp(kept[cut[:, q], q]) < 1e-3 * max(1.0, kept[:, q].max())


def test_energy_of_split_and_resolved_nodes(stack, table_ds):
    """int f cos dOmega + R_delta <= albedo at every node and bin, and = albedo where the
    table's own grid sum (before the split) matched it; the deficits are reported.

    At a split node the grid keeps the table's values outside the peak's footprint and at
    least the background inside, the delta carries albedo_specular: the total is the table's
    grid sum minus what was removed plus the delta, never more than the albedo unless the
    table's grid already carried more. Error budget, per node and bin: (a) the rim -- the
    hemisphere integral drops the part of the bilinear interpolant beyond the unit circle;
    that part, ``lost``, is computed exactly from the stored grid (_rim_terms) and added
    back; (b) resolved nodes keep the table's values, whose grid sum differs from the table's
    albedo by at most the delta reflectance times the grid-sum error of the unit ball kernel
    on the node's mirror direction (_kernel_grid_error) plus the grid sum's own rim error
    (cell area beyond the circle, ``riemann``); (c) 1e-3 of the albedo for float32 storage,
    the 256^2 quadrature of the interpolant and the table's own integration.
    """
    albedo = table_ds.albedo.values
    aspec = table_ds.albedo_specular.values
    raw_sum = np.nansum(table_ds.brdf.values, axis=(3, 4)) * H * H      # (theta, ratio, bin)
    worst = {True: 0.0, False: 0.0}
    report = []
    for i, t in enumerate(THETAS_DEG):
        for j, r in enumerate(RATIOS):
            lost, riemann = _rim_terms(_node_grid(stack, 0, i, j))
            for phi in (0.0, 2.2):  # isotropic: any azimuth of wi gives the node
                acc, spec, split = _total(stack, 0, _wi(t, phi), r, n=256)
                assert split == bool(stack.node_delta[i * len(RATIOS) + j])
                tol = 1e-3 * albedo[i, j]
                total = acc + spec + lost
                if split:
                    np.testing.assert_allclose(spec, aspec[i], rtol=1e-12)
                    own = albedo[i, j] - raw_sum[i, j]          # the table's own deficit
                    assert np.all(total <= albedo[i, j] + tol), (t, r, total, albedo[i, j])
                    matched = np.abs(own) <= 5e-3 * albedo[i, j]
                    assert matched.any()
                    assert np.all(np.abs(total - albedo[i, j])[matched]
                                  <= tol + np.abs(own)[matched]), (t, r, total, own)
                    report.append((t, r, float(np.max((albedo[i, j] - total) / albedo[i, j])),
                                   float(np.max(own / albedo[i, j]))))
                else:
                    tol = tol + riemann + aspec[i] * _kernel_grid_error(r, math.radians(t), RES)
                    assert np.all(np.abs(total - albedo[i, j]) <= tol), (t, r, total, tol)
                err = acc + spec - albedo[i, j]
                worst[split] = max(worst[split], float(np.max(np.abs(err) / albedo[i, j])))
    print("split nodes (theta, rho/s, deficit, the table's own grid-sum deficit):",
          [f"{t:g} {r:g} {100 * d:+.2f} % {100 * o:+.2f} %" for t, r, d, o in report[::2]])
    # what the renderer sees, rim included: split nodes within 0.75 % (the table's own grid-sum
    # deficit, up to 0.37 %, plus the rim), resolved within 2.5 %
    # (the 2 % at 60 deg, ratio 0.3, where the kernel reaches the horizon)
    assert worst[True] < 0.0075 and worst[False] < 0.025


@pytest.fixture(scope="module")
def flat_table(tmp_path_factory):
    from scatterkit.heightmap import HeightMap

    hm = HeightMap(np.zeros((64, 64)), 0.2e-6, 0.2e-6)
    return _make_table(hm, tmp_path_factory.mktemp("dif") / "flat.nc", THETAS_DEG,
                       [0.0003, 0.08])


def test_a_mirror_is_all_delta_whatever_the_grid_sampled(flat_table, sampling):
    """A flat surface: the table is the pure point-sampled peak (the Hann window's main lobe,
    side lobes and the interpolation's support; its grid sum is 0.77-1.0 of the reflectance
    on this grid). After the split the grid keeps no more than 2e-3 of the albedo beyond what
    the table itself puts beside the coherent part -- the footprint contains the peak -- and
    grid + delta is the albedo within that: a peak the grid sampled low is not a deficit."""
    ds = _load(flat_table)
    st = dv.build_stack([_spec([flat_table])], sampling)
    assert st.node_delta.reshape(len(THETAS_DEG), 2)[:, 0].all()
    for i, t in enumerate(THETAS_DEG):
        for j in (0, 1):
            if not st.node_delta[i * 2 + j]:
                continue
            raw = np.nan_to_num(ds.brdf.values[i, j]).sum(axis=(1, 2)) * H * H
            grid = _node_grid(st, 0, i, j).sum(axis=(0, 1)) * H * H
            spec = np.zeros(4)
            assert dv.dif_specular(st, 0, math.cos(math.radians(t)), ds.source_ratio.values[j],
                                   spec)
            alb = ds.albedo.values[i, j]
            assert np.all(raw > 0.7 * alb)
            # nothing beyond what the albedo puts beside the delta (albedo - albedo_specular,
            # up to 0.9 % here: the table's integration of a flat mirror) and 2e-3
            beside = np.maximum(alb - ds.albedo_specular.values[i], 0.0)
            assert np.all(grid < beside + 2e-3 * alb), (t, j, grid / alb, beside / alb)
            np.testing.assert_allclose(spec, ds.albedo_specular.values[i], rtol=1e-12)
            # grid + delta: at most the albedo, at least the albedo less what it puts beside
            # the delta (a peak the grid sampled low is made whole by the delta)
            assert np.all(grid + spec <= alb * (1 + 2e-3))
            assert np.all(grid + spec >= alb - beside - 2e-3 * alb)

def test_interpolation_keeps_the_peak_at_the_mirror_and_the_energy(stack, table_ds):
    # between incidence nodes the lookup is at a fixed surface frequency: one peak at the
    # mirror direction, not two half peaks at the nodes' mirrors
    u, v = _argmax(stack, 0, *_wi(30.0, 0.7), 0.3, 256)
    assert math.hypot(u + 0.5 * math.cos(0.7), v + 0.5 * math.sin(0.7)) < H
    # energy between nodes: within the nodes' totals (linear interpolation of each node's
    # grid, minus what the shift moves past the horizon)
    for t, (i0, i1), r, j in [(30.0, (1, 2), 0.3, 2), (10.0, (0, 1), 0.08, 0)]:
        acc, spec, _ = _total(stack, 0, _wi(t), r)
        lo = np.minimum(table_ds.albedo.values[i0, j], table_ds.albedo.values[i1, j])
        hi = np.maximum(table_ds.albedo.values[i0, j], table_ds.albedo.values[i1, j])
        assert np.all(acc + spec >= lo - 0.01) and np.all(acc + spec <= hi + 0.002)
    # between a split and a resolved ratio the delta carries the split node's weight
    out = np.zeros(stack.wavelengths_m.size)
    x = (math.log(0.11) - math.log(0.08)) / (math.log(0.15) - math.log(0.08))
    assert dv.dif_specular(stack, 0, 1.0, 0.11, out)
    np.testing.assert_allclose(out, (1 - x) * table_ds.albedo_specular.values[0], rtol=1e-9)
    # clamped outside the ratio range
    a, b = np.zeros(4), np.zeros(4)
    dv.dif_eval(stack, 0, *_wi(20.0), 0.3, 0.1, 0.95, 0.9, a)
    dv.dif_eval(stack, 0, *_wi(20.0), 0.3, 0.1, 0.95, 0.3, b)
    np.testing.assert_array_equal(a, b)


def test_wavelengths_are_resampled_linearly(wave_table, table_ds, stack):
    wl = table_ds.wavelength.values
    edges = np.array([wl[0], 0.5 * (wl[1] + wl[2]), wl[3]])
    target = SpectralSampling(edges, np.array([wl[0] + 0.25 * (wl[1] - wl[0]), wl[3]]))
    other = dv.build_stack([_spec([wave_table])], target)
    # a resolved node away from the peak: the stored values are the table's, interpolated
    i, j, iv, iu = 2, 2, 16, 6
    raw = table_ds.brdf.values[i, j, :, iv, iu].astype(float)
    want = np.array([0.75 * raw[0] + 0.25 * raw[1], raw[3]])
    np.testing.assert_allclose(_node_grid(other, 0, i, j)[iv, iu], want, rtol=1e-6)
    np.testing.assert_allclose(_node_grid(stack, 0, i, j)[iv, iu], raw, rtol=1e-6)


def test_below_the_horizon_nothing_is_reflected(stack):
    out = np.ones(4)
    dv.dif_eval(stack, 0, 0.3, 0.0, -0.95, 0.1, 0.0, 0.99, 0.1, out)
    assert not out.any()
    dv.dif_eval(stack, 0, 0.3, 0.0, 0.95, 0.1, 0.0, -0.99, 0.1, out)
    assert not out.any()
    assert dv.dif_sample(stack, 0, 0.3, 0.0, -0.95, 0.1, 0.5, 0.5, 0.5, out)[2] <= 0.0
    assert not out.any()
    assert dv.dif_pdf(stack, 0, 0.3, 0.0, 0.95, 0.1, 0.0, -0.99, 0.1) == 0.0


# -- sampling ----------------------------------------------------------------------------------
@pytest.mark.parametrize("theta, phi, ratio", [(20.0, 0.0, 0.08), (0.0, 1.0, 0.3),
                                               (30.0, 2.5, 0.11)])
def test_sample_mean_equals_the_hemispherical_integral(stack, theta, phi, ratio):
    """E[weight] = int f cos + R_delta; tolerance 4 standard errors of the sample mean plus
    the 512^2 quadrature error of the reference (< 1e-4)."""
    n = 200_000
    wi = _wi(theta, phi)
    weights = np.zeros((n, 4))
    dirs = np.zeros((n, 3))
    kind = np.zeros(n, np.int64)
    _draw(stack, 0, *wi, ratio, n, 12345, weights, dirs, kind)
    acc, spec, split = _total(stack, 0, wi, ratio)
    mean = weights.mean(axis=0)
    sem = weights.std(axis=0) / math.sqrt(n)
    assert np.all(np.abs(mean - (acc + spec)) < 4 * sem + 1e-4), (mean, acc + spec, sem)
    assert (kind == 1).any() == split
    # the delta goes to the mirror direction
    if split:
        np.testing.assert_allclose(dirs[kind == 1][0], [-wi[0], -wi[1], wi[2]], atol=1e-12)
    # importance sampling follows f cos: the lobe weights vary little
    lobe = weights[kind == 0].mean(axis=1)
    assert lobe.std() < 0.6 * lobe.mean()


@pytest.mark.parametrize("theta, ratio", [(20.0, 0.08), (40.0, 0.3)])
def test_sampled_directions_follow_the_pdf_and_f_cos(stack, theta, ratio):
    """Counts in 16 x 16 (u, v) bins (+ 'delta' and 'nothing' classes) against the pdf that
    dif_pdf reports (multinomial chi-square), and the weighted histogram against the
    integral of f cos per bin (z-scores from the per-bin sample variance)."""
    from scipy import stats

    n, nb = 200_000, 16
    wi = _wi(theta)
    weights = np.zeros((n, 4))
    dirs = np.zeros((n, 3))
    kind = np.zeros(n, np.int64)
    _draw(stack, 0, *wi, ratio, n, 777, weights, dirs, kind)
    prob = np.zeros((nb, nb))
    energy = np.zeros((nb, nb))
    _binned(stack, 0, *wi, ratio, nb, 8, prob, energy)     # bins hold whole grid cells
    lobe = kind == 0
    iu = np.clip(((dirs[lobe, 0] + 1) / (2 / nb)).astype(int), 0, nb - 1)
    iv = np.clip(((dirs[lobe, 1] + 1) / (2 / nb)).astype(int), 0, nb - 1)
    counts = np.zeros((nb, nb))
    np.add.at(counts, (iv, iu), 1)
    spec = np.zeros(4)
    dv.dif_specular(stack, 0, wi[2], ratio, spec)
    # at a node: P_delta = mean R_delta / (mean R_delta + the node's lobe integral)
    node = THETAS_DEG.index(theta) * len(RATIOS) + RATIOS.index(ratio)
    p_delta = spec.mean() / (spec.mean() + stack.node_diffuse[node]) if spec.any() else 0.0
    expected = np.concatenate([prob.ravel(), [p_delta, 1 - p_delta - prob.sum()]]) * n
    observed = np.concatenate([counts.ravel(), [(kind == 1).sum(), (kind == -1).sum()]])
    keep = expected > 5
    assert observed[~keep].sum() <= max(20.0, 3 * expected[~keep].sum())
    chi2 = float(np.sum((observed[keep] - expected[keep]) ** 2 / expected[keep]))
    assert stats.chi2.sf(chi2, keep.sum() - 1) > 1e-3, chi2
    # weighted: sum of weights per bin / n estimates the bin's integral of f cos
    wsum = np.zeros((nb, nb))
    wsq = np.zeros((nb, nb))
    wl = weights[lobe].mean(axis=1)
    np.add.at(wsum, (iv, iu), wl)
    np.add.at(wsq, (iv, iu), wl * wl)
    est = wsum / n
    var = np.maximum(wsq / n - est**2, 1e-30) / n
    sel = energy > 1e-3 * energy.sum()
    z2 = (est[sel] - energy[sel]) ** 2 / var[sel]
    assert stats.chi2.sf(float(z2.sum()), int(sel.sum())) > 1e-3
    assert abs(est.sum() - energy.sum()) < 0.01 * energy.sum()


# -- axis order -----------------------------------------------------------------------------------
def test_tables_in_any_axis_order_give_the_same_stack(wave_table, table_ds, sampling, tmp_path):
    """A table whose coordinates descend (``scatterkit table --source-distance 5mm:3.3m:4:log``
    writes source_ratio descending) and whose dimensions are stored in another order is read as
    the same table: info grids ascending, identical lookups, deltas and albedos."""
    rev = table_ds.isel(theta_i=slice(None, None, -1), source_ratio=slice(None, None, -1),
                        wavelength=slice(None, None, -1), u=slice(None, None, -1),
                        v=slice(None, None, -1))
    rev["wavelength_edges"] = ("wavelength_edge", table_ds.wavelength_edges.values[::-1])
    rev = rev.transpose("wavelength", "u", "source_ratio", "v", "theta_i", ...)
    path = tmp_path / "reversed.nc"
    rev.to_netcdf(path, engine="h5netcdf")
    assert np.all(np.diff(xr_load(path).source_ratio.values) < 0)   # really stored descending
    info, ref = dv.load_table_info(path), dv.load_table_info(wave_table)
    for name in ("theta_i_rad", "source_ratio", "wavelengths_m", "wavelength_edges_m"):
        np.testing.assert_array_equal(getattr(info, name), getattr(ref, name))
    a = dv.build_stack([_spec([wave_table])], sampling)
    b = dv.build_stack([_spec([path])], sampling)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    out_a, out_b = np.zeros(sampling.size), np.zeros(sampling.size)
    dv.dif_eval(b, 0, *_wi(33.0), 0.1, 0.2, 0.97, 0.11, out_b)
    dv.dif_eval(a, 0, *_wi(33.0), 0.1, 0.2, 0.97, 0.11, out_a)
    assert np.all(out_a > 0)
    np.testing.assert_array_equal(out_a, out_b)


def test_repeated_coordinates_are_refused(table_ds, tmp_path):
    bad = table_ds.copy(deep=True)
    bad = bad.assign_coords(source_ratio=[0.08, 0.15, 0.15])
    path = tmp_path / "repeated.nc"
    bad.to_netcdf(path, engine="h5netcdf")
    with pytest.raises(dv.TableError, match="repeated values"):
        dv.load_table_info(path)


def xr_load(path):
    return _load(path)


# -- azimuth symmetries --------------------------------------------------------------------------
def _rotated_copy(ds, path, quarter_turns):
    """The table of the surface turned by quarter_turns * 90 deg about z (phi_i moves along)."""
    out = ds.copy(deep=True)
    b = out.brdf.values
    for _ in range(quarter_turns):  # new(u, v) = old(v, -u)
        b = np.swapaxes(b[..., ::-1, :], -1, -2)
    out["brdf"].values[:] = b
    out.attrs["phi_i_rad"] = quarter_turns * math.pi / 2
    out.to_netcdf(path, engine="h5netcdf")
    return path


def test_isotropic_mirror_and_none_agree_at_the_table_azimuths(table_ds, sampling, tmp_path):
    sym = table_ds.copy(deep=True)    # make the table exactly symmetric about its plane
    sym["brdf"].values[:] = 0.5 * (sym.brdf.values + sym.brdf.values[..., ::-1, :])
    paths = [_rotated_copy(sym, tmp_path / f"r{k}.nc", k) for k in range(4)]
    st = dv.build_stack([_spec(paths[:1]), _spec(paths[:2], "mirror"),
                         _spec(paths, "none")], sampling)
    rng = np.random.default_rng(4)
    a, b, c = np.zeros(4), np.zeros(4), np.zeros(4)
    for phi in (0.0, math.pi / 2, math.pi, 1.5 * math.pi):
        wi = _wi(35.0, phi)
        for _ in range(20):
            z = rng.uniform(0.1, 1.0)
            ang = rng.uniform(0, 2 * math.pi)
            wo = (math.sqrt(1 - z * z) * math.cos(ang), math.sqrt(1 - z * z) * math.sin(ang), z)
            dv.dif_eval(st, 0, *wi, *wo, 0.2, a)
            dv.dif_eval(st, 1, *wi, *wo, 0.2, b)
            dv.dif_eval(st, 2, *wi, *wo, 0.2, c)
            np.testing.assert_allclose(b, a, rtol=1e-6, atol=1e-9)
            np.testing.assert_allclose(c, a, rtol=1e-6, atol=1e-9)
    # between the tables: the same energy (up to what the shift moves past the horizon) and
    # the peak at the mirror
    for phi in (0.4, 2.0, 4.0, 5.9):
        wi = _wi(35.0, phi)
        e0 = _moments(st, 0, *wi, 0.3, 256)[0]
        for d in (1, 2):
            e = _moments(st, d, *wi, 0.3, 256)[0]
            assert abs(e - e0) < 0.01 * e0
            u, v = _argmax(st, d, *wi, 0.3, 256)
            assert math.hypot(u + wi[0], v + wi[1]) < H


def test_mirror_symmetry_rejects_tables_outside_the_quadrant(table_ds, sampling, tmp_path):
    path = _rotated_copy(table_ds, tmp_path / "r2.nc", 2)
    with pytest.raises(dv.TableError, match=r"phi_i in \[0, 90\]"):
        dv.build_stack([_spec([path], "mirror")], sampling)


# -- geometric mode ------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def brushed_map():
    # brushed along x: l = 2 um along, 0.6 um across; slopes ~0.06 along x, ~0.16 across;
    # rough enough (g ~ 3) that the wave lobe is the Kirchhoff one
    return synth.brushed_surface(64, 0.2e-6, 80e-9, 2e-6, 0.6e-6, seed=6)


@pytest.fixture(scope="module")
def brushed_table(brushed_map, tmp_path_factory):
    return _make_table(brushed_map, tmp_path_factory.mktemp("dif") / "brushed.nc",
                       [0.0, 20.0], [0.3])


def test_geometric_small_slopes_give_fresnel_with_the_peak_at_the_mirror(sampling):
    """Albedo = <F(theta_d)(1 - s.wi_perp / cos_i)> = F + s2 (F''/2 - F' tan) + O(s^4) for
    slopes of variance s2 in the plane of incidence; tolerance: that second-order term plus
    1e-3 F (the slope histogram drops the 0.1 % of samples beyond its range). At 0-40 deg
    the lobe (width ~2 x slope) stays clear of the horizon, so no rim term."""
    hm = synth.gaussian_random_surface(64, 0.2e-6, 20e-9, 0.5e-6, seed=2)
    st = dv.build_stack([_spec([], "isotropic", "geometric", surface=hm,
                               conductor="aluminium", resolution=RES)], sampling)
    h = hm.heights_m
    s2 = float(np.var((h[1:-1, 2:] - h[1:-1, :-2]) / (2 * hm.pitch_x_m)))
    assert 0.001 < s2 < 0.005
    eps = Material.resolve("aluminium").index(sampling.wavelengths_m) ** 2
    assert not dv.dif_specular(st, 0, 0.9, 0.01, np.zeros(4))
    for t in (0.0, 20.0, 40.0):
        th = math.radians(t)
        dt = 1e-3
        f0, fp, fm = (fresnel_reflectance(x, eps) for x in (th, th + dt, abs(th - dt)))
        second = s2 * ((fp - 2 * f0 + fm) / (2 * dt * dt) - (fp - fm) / (2 * dt) * math.tan(th))
        acc = np.zeros(4)
        _hemi(st, 0, *_wi(t, 0.3), 0.01, 512, acc)
        assert np.all(np.abs(acc - f0) <= np.abs(second) + 1e-3 * f0), (t, acc, f0, second)
        u, v = _argmax(st, 0, *_wi(t, 0.3), 0.01, 256)
        mu, mv = -math.sin(th) * math.cos(0.3), -math.sin(th) * math.sin(0.3)
        assert math.hypot(u - mu, v - mv) < H
        _, cu, cv, *_ = _moments(st, 0, *_wi(t, 0.3), 0.01, 256)
        assert math.hypot(cu - mu, cv - mv) < 0.5 * H


def test_geometric_brushed_lobe_is_elongated_across_like_the_wave_table(
        brushed_map, brushed_table, sampling):
    """Both lobes are elongated along v (across the brushing along x). Quantitatively, the
    second moment of the Kirchhoff lobe is that of the phase gradient (Parseval): about
    4 <s^2> per axis, as the geometric one; the wave lobe adds the source kernel's variance
    (ratio cos(theta))^2 / 5 along u, ratio^2 / 5 along v (projected ball), and its coherent
    fraction c sits at the mirror: (var_wave - kernel) / (1 - c) ~ var_geometric. Tolerance
    30 %: the Hann window weights the middle of the patch (the windowed slope variance of this
    map differs from the plain one by 8 %), obliquity and Fresnel vary across the lobe."""
    ds = _load(brushed_table)
    st = dv.build_stack([_spec([brushed_table], "mirror"),
                         _spec([], "mirror", "geometric", surface=brushed_map,
                               conductor="aluminium", resolution=RES)], sampling)
    for i, t in enumerate((0.0, 20.0)):
        th = math.radians(t)
        wi = _wi(t)
        _, _, _, wu, wv, wuv = _moments(st, 0, *wi, 0.3, 256)
        _, cu, cv, gu, gv, guv = _moments(st, 1, *wi, 0.3, 256)
        assert wv > 3 * wu and gv > 3 * gu
        assert abs(wuv) < 0.1 * math.sqrt(wu * wv) and abs(guv) < 0.1 * math.sqrt(gu * gv)
        assert math.hypot(cu + math.sin(th), cv) < 0.5 * H
        c = float(np.mean(ds.albedo_specular.values[i] / ds.albedo.values[i, 0]))
        ku, kv = (0.3 * math.cos(th)) ** 2 / 5, 0.3**2 / 5
        assert (wu - ku) / (1 - c) == pytest.approx(gu, rel=0.3)
        assert (wv - kv) / (1 - c) == pytest.approx(gv, rel=0.3)


def test_geometric_mode_reads_the_surface_file_and_defaults_to_the_tables_material(
        brushed_map, brushed_table, sampling, tmp_path):
    from scatterkit.data_formats import write

    path = tmp_path / "brushed.x3p"
    write(brushed_map, path)
    st_file = dv.build_stack([_spec([brushed_table], "mirror", "geometric", surface=path)],
                             sampling)
    st_map = dv.build_stack([_spec([], "mirror", "geometric", surface=brushed_map,
                                   conductor="aluminium", resolution=RES)], sampling)
    np.testing.assert_allclose(st_file.brdf, st_map.brdf, rtol=1e-5, atol=1e-6)
    assert st_file.mat_mode[0] == 1 and not st_file.node_delta.any()
    assert st_file.theta_rad.size == len(dv.GEOMETRIC_THETA_DEG)


# -- the build: fast paths against the plain numpy formulation ----------------------------------
def _slope_pdf_reference(hm, sym):
    """The slope histogram as np.quantile / np.histogram2d of the stored samples."""
    h = np.asarray(hm.heights_m, dtype=float)
    sx = (h[1:-1, 2:] - h[1:-1, :-2]) / (2 * hm.pitch_x_m)
    sy = (h[2:, 1:-1] - h[:-2, 1:-1]) / (2 * hm.pitch_y_m)
    ok = np.isfinite(sx) & np.isfinite(sy)
    sx, sy = sx[ok], sy[ok]
    if sym == 0:
        ang = np.arange(16) * (2 * math.pi / 16)
        c, s = np.cos(ang)[:, None], np.sin(ang)[:, None]
        sx, sy = (c * sx - s * sy).ravel(), (s * sx + c * sy).ravel()
    elif sym == 1:
        sx = np.concatenate([sx, -sx, sx, -sx])
        sy = np.concatenate([sy, sy, -sy, -sy])
    n_total = sx.size
    s_max = max(1.1 * float(np.quantile(np.maximum(np.abs(sx), np.abs(sy)), 0.999)), 1e-6)
    n_bins = int(np.clip(round(math.sqrt(n_total) / 4), 24, 128))
    ds = 2 * s_max / n_bins
    hist, _, _ = np.histogram2d(sy, sx, bins=n_bins, range=[[-s_max, s_max], [-s_max, s_max]])
    k = np.array([0.25, 0.5, 0.25])
    hist = np.apply_along_axis(lambda r: np.convolve(r, k, mode="same"), 0, hist)
    hist = np.apply_along_axis(lambda r: np.convolve(r, k, mode="same"), 1, hist)
    return hist / (n_total * ds * ds), s_max, ds, n_total


def _geometric_grid_reference(pdf, s_max, ds, theta, phi, res, fres, sub=4):
    """Cell averages of the slope-distribution BRDF, vectorised numpy (map_coordinates for
    the bilinear slope density, np.interp for the Fresnel factor)."""
    from scipy.ndimage import map_coordinates

    cos_grid, fvals = fres
    nl = fvals.shape[1]
    cell = 2.0 / res
    off = (np.arange(sub) + 0.5) / sub * cell
    edges = -1.0 + np.arange(res) * cell
    ex = edges[None, :, None, None] + off[None, None, None, :]
    ey = edges[:, None, None, None] + off[None, None, :, None]
    ex, ey = (a.reshape(-1) for a in np.broadcast_arrays(ex, ey))
    r2 = ex * ex + ey * ey
    ok = r2 < 1.0
    out = np.zeros((ex.size, nl))
    ci = math.cos(theta)
    wix, wiy = math.sin(theta) * math.cos(phi), math.sin(theta) * math.sin(phi)
    ez = np.sqrt(np.clip(1.0 - r2[ok], 0.0, None))
    hx, hy, hz = ex[ok] + wix, ey[ok] + wiy, ez + ci
    norm = np.sqrt(hx * hx + hy * hy + hz * hz)
    hx, hy, hz = hx / norm, hy / norm, hz / norm
    cos_d = np.clip(wix * hx + wiy * hy + ci * hz, 0.0, 1.0)
    good = hz > 1e-9
    slope_x = np.where(good, -hx / np.where(good, hz, 1.0), 1e9)
    slope_y = np.where(good, -hy / np.where(good, hz, 1.0), 1e9)
    coords = np.stack([(slope_y + s_max) / ds - 0.5, (slope_x + s_max) / ds - 0.5])
    p = map_coordinates(pdf, coords, order=1, mode="constant", cval=0.0)
    base = np.where(good, p / (4.0 * ci * np.maximum(ez, 1e-12) * hz**4), 0.0)
    for il in range(nl):
        out[ok, il] = base * np.interp(cos_d, cos_grid, fvals[:, il])
    return out.reshape(res, res, sub, sub, nl).mean(axis=(2, 3)).astype(np.float32)


@pytest.mark.parametrize("n", [16, 17, 999, 4096])
def test_streamed_slope_quantile_is_numpys(n):
    rng = np.random.default_rng(n)
    # quantised slopes: ties across the rotations and within the located bins
    sx = np.round(rng.normal(0, 0.1, n), 3)
    sy = np.round(rng.normal(0, 0.3, n), 3)
    ang = np.arange(16) * (2 * math.pi / 16)
    c, s = np.cos(ang), np.sin(ang)
    for mode, rep in ((0, 1), (1, 4), (1, 1)):
        if mode == 0:
            m = np.maximum(np.abs(c[:, None] * sx - s[:, None] * sy),
                           np.abs(s[:, None] * sx + c[:, None] * sy)).ravel()
        else:
            m = np.tile(np.maximum(np.abs(sx), np.abs(sy)), rep)
        srt = np.sort(m)
        for q in (0.0, 0.3, 0.5, 0.999, 1.0):
            got = dvg._quantile_linear(m.size, q, lambda lo, hi, mode=mode, rep=rep:
                                      dvg._max_abs_order_stats(sx, sy, c, s, mode, lo // rep,
                                                              hi // rep))
            assert got == np.quantile(m, q), (mode, rep, q)
            lo, hi = int(q * (m.size - 1)), min(int(q * (m.size - 1)) + 1, m.size - 1)
            assert dvg._max_abs_order_stats(sx, sy, c, s, mode, lo // rep, hi // rep) == (
                srt[lo], srt[hi])


@pytest.mark.parametrize("sym", [0, 1, 2])
def test_slope_pdf_matches_the_stored_sample_histogram(brushed_map, sym):
    pdf, s_max, ds = dvg._slope_pdf(brushed_map, sym)
    ref, s_ref, ds_ref, n_total = _slope_pdf_reference(brushed_map, sym)
    assert s_max == pytest.approx(s_ref, rel=1e-12) and ds == pytest.approx(ds_ref, rel=1e-12)
    # the same bins: at most a sample or two on a bin edge may land in the neighbour
    assert np.abs(pdf - ref).sum() * ds * ds <= 2.0 / n_total


def test_geometric_grids_match_the_numpy_reference(brushed_map, sampling):
    pdf, s_max, ds = dvg._slope_pdf(brushed_map, 1)
    fres = dvg._fresnel_lookup("aluminium", np.asarray(sampling.wavelengths_m))
    thetas = np.radians([0.0, 30.0, 70.0, 88.0])
    for phi in (0.0, 0.7, math.pi / 2):
        got = dvg._geometric_grids(pdf, s_max, ds, thetas, phi, RES, fres)
        assert got.dtype == np.float32 and got.shape == (thetas.size, RES, RES, 4)
        for k, t in enumerate(thetas):
            ref = _geometric_grid_reference(pdf, s_max, ds, float(t), phi, RES, fres)
            np.testing.assert_allclose(got[k], ref, rtol=1e-6, atol=0)


def test_sampling_tables_are_float32_and_exactly_what_the_sampler_draws(stack, sampling):
    """pmf is the product of the stored marginal and conditional CDF steps (what dif_sample
    picks) and within 1e-7 of the ideal float64 weights; the CDFs are within float32
    rounding of the ideal ones."""
    st = stack
    assert st.pmf.dtype == np.float32 and st.cdf_u.dtype == np.float32
    assert st.cdf_v.dtype == np.float64
    uu, vv = dvt._cell_centres(RES)
    inside = uu * uu + vv * vv < 1.0
    for k in range(st.node_cell0.size):
        c0, r0 = int(st.node_cell0[k]), int(st.node_row0[k])
        grid = st.brdf[c0:c0 + RES * RES].reshape(RES, RES, -1).astype(np.float64)
        pmf = st.pmf[c0:c0 + RES * RES].reshape(RES, RES).astype(np.float64)
        cu = st.cdf_u[c0:c0 + RES * RES].reshape(RES, RES).astype(np.float64)
        cv = st.cdf_v[r0:r0 + RES]
        steps_u = np.diff(cu, axis=1, prepend=0.0)
        steps_v = np.diff(cv, prepend=0.0)
        np.testing.assert_allclose(pmf, steps_v[:, None] * steps_u, rtol=1e-7, atol=0)
        assert np.all(steps_u >= 0) and np.all(steps_v >= 0) and np.all(cu[:, -1] == 1.0)
        # the ideal weights: (m + box m) / 2, normalised
        m = grid.mean(axis=-1)
        pad = np.pad(m, 1)
        box = sum(pad[1 + a:1 + a + RES, 1 + b:1 + b + RES]
                  for a in (-1, 0, 1) for b in (-1, 0, 1)) / 9.0
        q = 0.5 * m + 0.5 * box
        q = q if q.sum() > 0 else inside.astype(float)
        ideal = q / q.sum()
        rows = ideal.sum(axis=1)
        np.testing.assert_allclose(pmf, ideal, rtol=0, atol=1e-7)
        ideal_u = np.where(rows[:, None] > 0, np.cumsum(ideal, axis=1) / rows[:, None],
                           (np.arange(RES) + 1.0) / RES)
        np.testing.assert_allclose(cu, ideal_u, rtol=0, atol=6e-8)
        np.testing.assert_allclose(cv, np.cumsum(rows), rtol=0, atol=1e-12)
        assert st.node_diffuse[k] == pytest.approx(m.sum() * H * H, rel=1e-12)


def test_identical_nodes_of_the_azimuth_tables_share_their_cells(brushed_map, sampling):
    """Geometric mirror mode: the normal-incidence node is the same in both azimuth tables and
    is stored once; every node still holds its own grid."""
    st = dv.build_stack([_spec([], "mirror", "geometric", surface=brushed_map,
                               conductor="aluminium", resolution=RES)], sampling)
    nth = len(dv.GEOMETRIC_THETA_DEG)
    t0, t1 = int(st.tab_node0[0]), int(st.tab_node0[1])
    assert st.node_cell0[t1] == st.node_cell0[t0] and st.node_row0[t1] == st.node_row0[t0]
    assert len(set(st.node_cell0.tolist())) == 2 * nth - 1
    assert st.brdf.shape[0] == st.pmf.size == (2 * nth - 1) * RES * RES
    pdf, s_max, ds = dvg._slope_pdf(brushed_map, 1)
    fres = dvg._fresnel_lookup("aluminium", np.asarray(sampling.wavelengths_m))
    theta = np.radians(dv.GEOMETRIC_THETA_DEG)
    for t, phi in enumerate((0.0, math.pi / 2)):
        grids = dvg._geometric_grids(pdf, s_max, ds, theta, phi, RES, fres)
        for i in range(nth):
            np.testing.assert_array_equal(_node_grid(st, 0, i, 0, t), grids[i])
    # the kernels see the same lobe through either table at normal incidence
    a, b = np.zeros(4), np.zeros(4)
    dv.dif_eval(st, 0, 0.0, 0.0, 1.0, 0.3, 0.1, math.sqrt(0.9), 0.01, a)
    dv.dif_eval(st, 0, 0.0, 1e-9, 1.0, 0.3, 0.1, math.sqrt(0.9), 0.01, b)
    np.testing.assert_allclose(a, b, rtol=1e-6)
