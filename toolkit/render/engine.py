"""Turn a scene into arrays, run the kernels in reproducible batches, and save the image.

:func:`render` is what ``scatterkit render`` calls. The light-tracing estimate is made in
batches of ``n_slots x paths_per_slot`` paths; slot ``i`` of batch ``b`` draws its random
numbers from a seed derived from ``(seed, b, i)`` only, and the slots are summed in a fixed
order, so a render with a given seed and path count is the same on every run and whatever
the number of threads. The spread of the per-batch images gives each pixel's standard error.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ScatterkitValueError
from . import film as _film

__all__ = ["Prepared", "prepare", "render", "save_render"]

PATHS_PER_SLOT = 1 << 14   # paths per slot and batch (fixed: it is part of the seed layout)
N_SLOTS = 4                # slots per batch (fixed for the same reason)


@dataclass(frozen=True)
class Prepared:
    """A scene compiled to numba arrays (see :mod:`scatterkit.render.integrator`)."""

    scene: Any
    geometry: Any
    stack: Any
    arrays: Any
    sampling: Any
    width: int
    height: int
    object_names: tuple[str, ...]


def _vec(v: Any) -> np.ndarray:
    return np.asarray(v, dtype=np.float64).reshape(3)


def _unit(v: np.ndarray, what: str) -> np.ndarray:
    n = float(np.linalg.norm(v))
    if not n > 0:
        raise ScatterkitValueError(f"{what} must be a non-zero vector, got {v.tolist()}")
    return v / n


def _object_triangles(obj: Any) -> tuple[np.ndarray, np.ndarray] | None:
    from . import geometry as geo

    if obj.shape == "rect":
        return geo.rect_triangles(_vec(obj.center), tuple(obj.size), _vec(obj.normal),
                                  _vec(obj.tangent))
    if obj.shape == "box":
        return geo.box_triangles(_vec(obj.center), tuple(obj.size), obj.rotate_z_rad)
    if obj.shape == "mesh":
        return geo.load_mesh(obj.file, scale=obj.scale, translate=tuple(obj.translate),
                             rotate_z_rad=obj.rotate_z_rad, smooth=obj.smooth)
    return None


def prepare(scene: Any, *, direct: str = "camera") -> Prepared:
    """Compile a :class:`scatterkit.render.scene.Scene` into the kernels' arrays.

    Parameters
    ----------
    scene : Scene
        A loaded and checked scene (:func:`scatterkit.render.scene.load_scene`).
    direct : {"camera", "light"}
        Who renders a surface lit straight from a source: the camera pass (default; one
        direction per source and camera ray, far less noise) or light tracing alone. Both
        are unbiased; the choice exists so that they can be checked against each other.

    Returns
    -------
    Prepared
    """
    from ..materials import Material
    from . import geometry as geo
    from .diffractive import build_stack
    from .integrator import (
        CONDUCTOR,
        DIELECTRIC,
        DIFFRACTIVE,
        DIFFUSE,
        EMITTER,
        PERFECT_MIRROR,
        SceneArrays,
    )

    if direct not in ("camera", "light"):
        raise ScatterkitValueError(f"direct must be 'camera' or 'light', got {direct!r}")
    st = scene.settings
    sampling = st.wavelengths
    wl = np.asarray(sampling.wavelengths_m, dtype=np.float64)
    nl = wl.size

    # -- media
    med_names = list(scene.media)
    med_sigma_s = np.zeros((max(1, len(med_names)), nl))
    med_sigma_t = np.zeros((max(1, len(med_names)), nl))
    for i, name in enumerate(med_names):
        m = scene.media[name]
        sig_s = m.sigma_s_per_m * (m.reference_wavelength_m / wl) ** 4
        med_sigma_s[i] = sig_s
        med_sigma_t[i] = sig_s + m.sigma_a_per_m

    # -- materials (scene materials, then one emitter per source)
    mat_names = list(scene.materials)
    n_mat = len(mat_names) + len(scene.sources)
    mat_type = np.zeros(n_mat, np.int32)
    mat_albedo = np.zeros((n_mat, nl))
    mat_eta = np.ones((n_mat, nl))
    mat_kappa = np.zeros((n_mat, nl))
    mat_ior = np.ones(n_mat)
    mat_medium = np.full(n_mat, -1, np.int32)
    mat_dif = np.full(n_mat, -1, np.int32)
    mat_geometric = np.zeros(n_mat, np.int32)
    mat_source = np.full(n_mat, -1, np.int32)
    dif_specs = []
    for i, name in enumerate(mat_names):
        m = scene.materials[name]
        kind = type(m).__name__
        if kind == "DiffuseSpec":
            mat_type[i] = DIFFUSE
            if getattr(m, "albedo_csv", None) is not None:
                from ..spectra import spectral_values

                vals = spectral_values(sampling, Path(m.albedo_csv))
                mat_albedo[i] = np.clip(vals / sampling.widths_m, 0.0, 1.0)
            else:
                mat_albedo[i] = float(m.albedo)
        elif kind == "ConductorSpec":
            if str(m.material).lower() == "perfect":
                mat_type[i] = PERFECT_MIRROR
            else:
                mat_type[i] = CONDUCTOR
                idx = np.asarray(Material.resolve(m.material).index(wl), dtype=complex)
                mat_eta[i], mat_kappa[i] = idx.real, idx.imag
        elif kind == "DielectricSpec":
            mat_type[i] = DIELECTRIC
            mat_ior[i] = float(m.ior)
            if m.medium is not None:
                mat_medium[i] = med_names.index(m.medium)
        elif kind == "DiffractiveSpec":
            mat_type[i] = DIFFRACTIVE
            mat_dif[i] = len(dif_specs)
            mat_geometric[i] = 1 if m.mode == "geometric" else 0
            dif_specs.append(m)
        else:  # pragma: no cover - the scene loader only makes the kinds above
            raise ScatterkitValueError(f"material {name!r}: unsupported kind {kind}")
    stack = build_stack(dif_specs, sampling)

    # -- sources
    n_src = len(scene.sources)
    if n_src == 0:
        raise ScatterkitValueError("the scene has no [[source]]: nothing would be lit")
    src_pos = np.array([_vec(s.position) for s in scene.sources])
    src_radius = np.array([float(s.radius_m) for s in scene.sources])
    src_radiance = np.array([_film.source_bins(sampling, s.spectrum, s.radiance)
                             for s in scene.sources])
    src_flux = 4.0 * math.pi**2 * src_radius[:, None] ** 2 * src_radiance
    power = src_flux @ _film.cmf_bins(sampling)[:, 1]
    src_cdf = np.cumsum(power) / power.sum()
    src_cdf[-1] = 1.0
    for k in range(n_src):
        j = len(mat_names) + k
        mat_type[j] = EMITTER
        mat_source[j] = k

    # -- objects and geometry
    tri_groups, spheres = [], []
    centres, radii, tangents, mats, names = [], [], [], [], []
    for i, obj in enumerate(scene.objects):
        tris = _object_triangles(obj)
        if tris is None:
            c = _vec(obj.center)
            r = float(obj.radius)
            spheres.append((c, r, i))
        else:
            verts, vnormals = tris
            tri_groups.append((verts, vnormals, i))
            pts = verts.reshape(-1, 3)
            c = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
            r = float(np.max(np.linalg.norm(pts - c, axis=1)))
        if obj.coherence_radius_m is not None:
            r = float(obj.coherence_radius_m)
        centres.append(c)
        radii.append(r)
        tangents.append(_vec(obj.tangent) if obj.tangent is not None else np.array([1., 0, 0]))
        mats.append(mat_names.index(obj.material))
        names.append(f"object #{i + 1} ({obj.shape})")
    for k, s in enumerate(scene.sources):
        i = len(scene.objects) + k
        spheres.append((src_pos[k], src_radius[k], i))
        centres.append(src_pos[k])
        radii.append(src_radius[k])
        tangents.append(np.array([1.0, 0.0, 0.0]))
        mats.append(len(mat_names) + k)
        names.append(f"source {s.name}")
    geometry = geo.build_geometry(tri_groups, spheres)

    # -- the medium each source sits in (a lamp inside a milky globe starts in the medium)
    src_medium = np.full(n_src, -1, np.int32)
    src_medium_obj = np.full(n_src, -1, np.int32)
    tris_of = {obj_id: verts for verts, _, obj_id in tri_groups}
    for i, obj in enumerate(scene.objects):
        m = mat_names.index(obj.material)
        if mat_medium[m] < 0:
            continue
        for k in range(n_src):
            if obj.shape == "sphere":
                inside = float(np.linalg.norm(src_pos[k] - _vec(obj.center))) < float(obj.radius)
            else:
                inside = geo.point_inside(tris_of[i], src_pos[k])
            if inside:
                src_medium[k] = mat_medium[m]
                src_medium_obj[k] = i

    # -- camera
    cam_spec = scene.camera
    pos = _vec(cam_spec.position)
    fwd = _unit(_vec(cam_spec.look_at) - pos, "[camera] look_at - position")
    right = np.cross(fwd, _vec(cam_spec.up))
    right = _unit(right, "[camera] up x view direction (up is parallel to the view)")
    up = np.cross(right, fwd)
    tan_w = math.tan(math.radians(float(cam_spec.fov_deg)) / 2.0)
    tan_h = tan_w * st.height / st.width
    cam = np.concatenate([pos, fwd, right, up, [tan_w, tan_h]])

    # -- flat smooth objects whose mirror images of the sources glint_pass draws
    n_obj = len(centres)
    obj_plane = np.zeros((n_obj, 4))
    obj_glint = np.zeros(n_obj, np.int32)
    for i, obj in enumerate(scene.objects):
        m = mat_names.index(obj.material)
        smooth = mat_type[m] in (CONDUCTOR, PERFECT_MIRROR, DIELECTRIC) or (
            mat_type[m] == DIFFRACTIVE and mat_geometric[m] == 0)
        if obj.shape == "rect" and smooth:
            n = _unit(_vec(obj.normal), "rect normal")
            obj_plane[i] = (*n, float(n @ _vec(obj.center)))
            obj_glint[i] = 1
    src_obj = np.arange(len(scene.objects), len(scene.objects) + n_src, dtype=np.int32)

    lo = [pos, *(c - r for c, r in zip(centres, radii, strict=True))]
    hi = [pos, *(c + r for c, r in zip(centres, radii, strict=True))]
    diag = float(np.linalg.norm(np.max(hi, axis=0) - np.min(lo, axis=0)))
    arrays = SceneArrays(
        obj_mat=np.asarray(mats, np.int32), obj_center=np.asarray(centres, np.float64),
        obj_radius=np.asarray(radii, np.float64), obj_tangent=np.asarray(tangents, np.float64),
        mat_type=mat_type, mat_albedo=mat_albedo, mat_eta=mat_eta, mat_kappa=mat_kappa,
        mat_ior=mat_ior, mat_medium=mat_medium, mat_dif=mat_dif, mat_geometric=mat_geometric,
        mat_source=mat_source, med_sigma_s=med_sigma_s, med_sigma_t=med_sigma_t,
        src_pos=src_pos, src_radius=src_radius, src_flux=src_flux, src_radiance=src_radiance,
        src_cdf=src_cdf, src_medium=src_medium, src_medium_obj=src_medium_obj,
        src_obj=src_obj, obj_plane=obj_plane, obj_glint=obj_glint, cam=cam,
        direct_camera=1 if direct == "camera" else 0,
        eps=max(1e-9, 1e-7 * diag),
    )
    return Prepared(scene=scene, geometry=geometry, stack=stack, arrays=arrays,
                    sampling=sampling, width=int(st.width), height=int(st.height),
                    object_names=tuple(names))


def _glint_pairs(prep: Prepared, rays_per_pixel: int) -> tuple[np.ndarray, ...]:
    """(object, source, samples) of every flat smooth object and source outside media.

    The samples are ``16 x rays_per_pixel`` per pixel the source's mirror image covers (at
    least 256), so its edge is resolved as finely as a pixel seen with that many rays.
    """
    a = prep.arrays
    cam = a.cam[:3]
    a_pix = 4.0 * a.cam[12] * a.cam[13] / (prep.width * prep.height)
    objs, srcs, counts = [], [], []
    for o in np.flatnonzero(a.obj_glint):
        n, d = a.obj_plane[o, :3], a.obj_plane[o, 3]
        for k in range(a.src_pos.shape[0]):
            if a.src_medium[k] >= 0:
                continue
            hs = float(n @ a.src_pos[k] - d)
            hc = float(n @ cam - d)
            if hs * hc <= 0:
                continue
            dist = float(np.linalg.norm(a.src_pos[k] - 2 * hs * n - cam))
            if dist <= a.src_radius[k]:
                continue
            sin_a = a.src_radius[k] / dist
            omega = 2 * math.pi * (1 - math.sqrt(1 - sin_a * sin_a))
            n_pix = omega / a_pix
            objs.append(o)
            srcs.append(k)
            counts.append(int(min(4e6, max(256.0, 16 * rays_per_pixel * max(1.0, n_pix)))))
    return (np.asarray(objs, np.int32), np.asarray(srcs, np.int32),
            np.asarray(counts, np.int64))


def _seed(seed: int, *stream: int) -> int:
    """A 31-bit seed for numba's generator from the user's seed and a stream label."""
    entropy = [int(seed) % (1 << 32), *stream]
    return int(np.random.SeedSequence(entropy).generate_state(1)[0] >> 1)


def render(
    scene: Any,
    *,
    spp: float | None = None,
    time_s: float | None = None,
    seed: int | None = None,
    progress: bool | None = None,
    direct: str = "camera",
    camera_spp: int | None = None,
) -> Any:
    """Render a scene: light tracing with camera connections plus the camera-side pass.

    Parameters
    ----------
    scene : Scene, str or Path
        A scene object or a TOML file (:mod:`scatterkit.render.scene`).
    spp : float, optional
        Light paths per pixel (total paths ``spp * width * height``); default the scene's.
    time_s : float, optional
        Instead of ``spp``: trace batches until this many seconds have passed (the image is
        then reproducible only batch by batch).
    seed : int, optional
        Seed (default the scene's ``[render] seed``).
    progress : bool, optional
        Show a progress bar with the remaining time (default: when stderr is a terminal).
    direct : {"camera", "light"}
        Estimator of the light that reaches a surface straight from a source (see
        :func:`prepare`).
    camera_spp : int, optional
        Camera rays per pixel of the camera-side estimators (direct lighting, emitters,
        glints); default the scene's. Where direct light dominates, this rather than ``spp``
        sets the noise.

    Returns
    -------
    xarray.Dataset
        ``radiance`` (y, x, wavelength), relative spectral radiance per metre of wavelength;
        ``XYZ`` and ``sRGB_linear`` (y, x, channel); ``Y_stderr`` (y, x), the standard error
        of Y from the spread of the batches; attributes with the path count, paths per second
        and the median relative noise of the lit pixels.
    """
    import sys

    import xarray as xr

    from .integrator import camera_pass, glint_pass, trace_light
    from .scene import Scene, load_scene

    if not isinstance(scene, Scene):
        scene = load_scene(scene)
    if spp is not None and time_s is not None:
        raise ScatterkitValueError("give either spp or time_s, not both")
    t0 = time.perf_counter()
    if camera_spp is not None:
        if int(camera_spp) < 1:
            raise ScatterkitValueError(f"camera_spp must be >= 1, got {camera_spp!r}")
        import dataclasses

        scene = dataclasses.replace(
            scene, settings=dataclasses.replace(scene.settings, camera_spp=int(camera_spp)))
    prep = prepare(scene, direct=direct)
    st = scene.settings
    seed = int(st.seed if seed is None else seed)
    w, h = prep.width, prep.height
    nl = prep.sampling.size
    g, d, a = prep.geometry, prep.stack, prep.arrays

    # the camera-side pass, in up to 16 independent sub-passes whose spread gives its noise
    n_sub = min(16, int(st.camera_spp))
    sub_spp = -(-int(st.camera_spp) // n_sub)
    cam_subs = np.zeros((n_sub, h, w, nl), np.float64)
    pair_obj, pair_src, pair_n = _glint_pairs(prep, int(st.camera_spp))
    pair_n = -(-pair_n // n_sub)
    for i in range(n_sub):
        row_seeds = np.array([_seed(seed, 0, i, r) for r in range(h)], np.int64)
        camera_pass(g, d, a, cam_subs[i], w, h, sub_spp, int(st.max_depth), row_seeds)
        glint_pass(g, d, a, cam_subs[i], w, h, pair_obj, pair_src, pair_n,
                   _seed(seed, 2, i) % (1 << 30))
    cam_film = cam_subs.mean(axis=0)
    ybar0 = _film.cmf_bins(prep.sampling)[:, 1]
    if n_sub >= 2:
        cam_y = cam_subs @ ybar0
        cam_var = cam_y.var(axis=0, ddof=1) / n_sub
    else:
        cam_var = np.zeros((h, w))
    del cam_subs

    stat_size = PATHS_PER_SLOT
    total = None if time_s is not None else round((st.spp if spp is None else spp) * w * h)
    if total is not None and total < 1:
        raise ScatterkitValueError(f"spp must give at least one path, got {spp!r}")
    films = np.zeros((N_SLOTS, h, w, nl), np.float32)
    acc = np.zeros((h, w, nl), np.float64)
    y_sum = np.zeros((h, w))
    y_sq = np.zeros((h, w))
    n_full = 0
    done = 0
    ybar = _film.cmf_bins(prep.sampling)[:, 1]
    show = sys.stderr.isatty() if progress is None else bool(progress)
    bar = None
    if show:
        from rich.progress import (
            BarColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )
        bar = Progress(TextColumn("rendering"), BarColumn(), TextColumn("{task.percentage:>5.1f}%"),
                       TextColumn("{task.fields[rate]}"), TimeElapsedColumn(),
                       TextColumn("ETA"), TimeRemainingColumn(), transient=True)
        bar.start()
        task = bar.add_task("render", total=total if total is not None else time_s, rate="")
    # compile (or load from the cache) before the clock starts, so paths/s is the tracing
    trace_light(g, d, a, films, w, h, int(st.max_depth), 0, np.zeros(N_SLOTS, np.int64))
    t_start = time.perf_counter()
    batch = 0
    try:
        while True:
            if total is not None:
                left = total - done
                if left <= 0:
                    break
                per_slot = min(PATHS_PER_SLOT, -(-left // N_SLOTS))
            else:
                if batch > 0 and time.perf_counter() - t_start >= time_s:
                    break
                per_slot = PATHS_PER_SLOT
            seeds = np.array([_seed(seed, 1, batch, i) for i in range(N_SLOTS)], np.int64)
            films[:] = 0.0
            trace_light(g, d, a, films, w, h, int(st.max_depth), int(per_slot), seeds)
            img = films.astype(np.float64).sum(axis=0)
            acc += img
            done += per_slot * N_SLOTS
            if batch == 0:
                stat_size = per_slot
            if per_slot == stat_size:  # each slot is an independent estimate of equal size
                ys = (films.astype(np.float64) @ ybar) / per_slot
                y_sum += ys.sum(axis=0)
                y_sq += (ys * ys).sum(axis=0)
                n_full += N_SLOTS
            batch += 1
            if bar is not None:
                el = time.perf_counter() - t_start
                bar.update(task, completed=done if total is not None else min(el, time_s),
                           rate=f"{done / max(el, 1e-9) / 1e6:.2f} Mpaths/s")
    finally:
        if bar is not None:
            bar.stop()
    t_trace = time.perf_counter() - t_start
    light = acc / max(done, 1)
    radiance = light + cam_film
    xyz = _film.spectral_to_xyz(radiance, prep.sampling)
    from ..measurement import xyz_to_srgb
    rgb = xyz_to_srgb(xyz, encode=False)
    # variance of one slot's estimate (stat_size paths), scaled to all the paths traced
    mean = y_sum / n_full
    var = np.maximum(y_sq / n_full - mean * mean, 0.0) * n_full / (n_full - 1)
    stderr = np.sqrt(var * stat_size / max(done, 1) + cam_var)
    y = xyz[..., 1]
    lit = y > 0.01 * np.nanpercentile(y, 99) if np.any(y > 0) else np.zeros_like(y, bool)
    noise = float(np.nanmedian(stderr[lit] / y[lit])) if lit.any() else math.nan
    ds = xr.Dataset(
        {
            "radiance": (("y", "x", "wavelength"), radiance.astype(np.float32),
                         {"units": "relative radiance per m of wavelength",
                          "long_name": "spectral radiance averaged over each pixel"}),
            "XYZ": (("y", "x", "channel"), xyz.astype(np.float32), {"units": "relative"}),
            "sRGB_linear": (("y", "x", "rgb"), rgb.astype(np.float32), {"units": "relative"}),
            "Y_stderr": (("y", "x"), stderr.astype(np.float32),
                         {"long_name": "standard error of Y (spread of the light-tracing batches "
                                       "and of the camera sub-passes)"}),
        },
        coords={"wavelength": ("wavelength", np.asarray(prep.sampling.wavelengths_m),
                               {"units": "m"}),
                "channel": ["X", "Y", "Z"], "rgb": ["R", "G", "B"]},
        attrs={
            "scene": str(getattr(scene, "path", "")),
            "seed": seed,
            "light_paths": int(done),
            "light_paths_per_pixel": done / (w * h),
            "camera_rays_per_pixel": n_sub * sub_spp,
            "trace_time_s": t_trace,
            "total_time_s": time.perf_counter() - t0,
            "paths_per_second": done / max(t_trace, 1e-12),
            "median_relative_noise": noise,
            "batches": batch,
        },
    )
    return ds


def save_render(ds: Any, output: str | Path, *, exposure: float | None = None) -> list[Path]:
    """Write ``output`` (.exr: linear sRGB; .nc: the whole Dataset) and a tone-mapped PNG.

    Returns the paths written: the file asked for, then ``<stem>.png`` and, for .exr output,
    ``<stem>.nc`` with the spectral radiance (the "float data").
    """
    output = Path(output)
    suffix = output.suffix.lower()
    if suffix not in (".exr", ".nc"):
        raise ScatterkitValueError(
            f"render output must end in .exr or .nc, got {output.name!r}")
    written = []
    attrs = {k: ds.attrs[k] for k in ("light_paths", "seed", "median_relative_noise")}
    if suffix == ".exr":
        written.append(_film.write_exr(output, ds["sRGB_linear"].values, attributes=attrs))
        nc = output.with_suffix(".nc")
    else:
        nc = output
    ds.to_netcdf(nc, engine="h5netcdf")
    if suffix == ".nc":
        written.append(nc)
    png = output.with_suffix(".png")
    written.append(_film.write_png(png, _film.tonemap_srgb8(ds["XYZ"].values,
                                                            exposure=exposure)))
    if suffix == ".exr":
        written.append(nc)
    return written
