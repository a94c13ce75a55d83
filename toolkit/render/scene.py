r"""Scene files for ``scatterkit render``: TOML in, validated frozen dataclasses out.

A scene is one TOML file. :func:`load_scene` reads it, converts every length to metres and every
angle to radians, resolves the file paths it names (relative paths are taken from the folder of
the TOML file) and checks everything that can be checked before rendering
(:func:`check_scene`): a defect raises :class:`SceneError` with one line that names the file, the
line, the table and the key, and says what is expected, e.g.::

    scene.toml:31: [[object]] #2 (shape "sphere"): key 'radius' = -0.01: expected a length > 0

Units
-----
*Lengths* are a number in metres (``0.06``) or a string with a unit (``"6 cm"``, ``"0.05mm"``,
``"250 nm"``; the units of :func:`scatterkit.units.parse_length`). A string without a unit is an
error, so no unit is ever guessed. *Positions* and other length vectors are three lengths
(``[0, -0.25, 0.12]`` or ``["0 cm", "1 cm", "6 cm"]``; the two forms may be mixed). *Directions*
(``normal``, ``tangent``, ``up``) are three plain numbers, any non-zero length. Angles are in
degrees where the key says so (``fov_deg``, ``rotate_z_deg``).

Tables
------
Only the tables below may appear; an unknown table or key is an error that suggests the closest
valid name.

``[render]`` (optional; every key has a default)
    ``width`` (int >= 1, default 512) and ``height`` (int >= 1, default 256): image size in
    pixels. ``spp`` (int >= 1, default 16): light paths per pixel; a render traces
    ``spp * width * height`` paths. ``camera_spp`` (int >= 1, default 4): camera rays per pixel
    for what the camera sees directly or through smooth surfaces (emitters, mirror images,
    coherent specular peaks). ``max_depth`` (int >= 1, default 8): path vertices.
    ``wavelengths`` (string, default ``"400nm:700nm:16"``): the spectral bins, ``"START:STOP:N"``
    or one wavelength (:meth:`scatterkit.spectra.SpectralSampling.from_string`; bare numbers are
    nm here); they must lie inside 360–830 nm. ``seed`` (int >= 0, default 0): random seed.

``[camera]`` (required): a pinhole camera.
    ``position`` (length vector, required), ``look_at`` (length vector, required, not the
    position), ``up`` (direction, default ``[0, 0, 1]``, not parallel to the view direction),
    ``fov_deg`` (required, horizontal field of view in degrees, in (0, 170)). The camera must be
    outside every closed object (sphere, box, closed mesh) and every source.

``[[source]]`` (one or more): spherical natural sources, uniform Lambertian emitters.
    ``name`` (string, default ``"source1"``, ``"source2"``, ... in file order; unique),
    ``position`` (length vector, required), ``radius`` (length > 0, required; it sets the
    coherence of the light, :math:`\rho/s`), ``spectrum`` (default ``"D65"``: a CIE illuminant
    name, ``"blackbody:3000K"`` or ``"3000K"``, a temperature in kelvin as a number, or a
    ``wavelength_nm,value`` CSV file; :func:`scatterkit.spectra.resolve_spectrum`; it must cover
    the wavelength bins), ``radiance`` (number > 0, default 1: the luminance :math:`Y` of the
    emitted radiance, relative units). A source may not cut through an object's surface.

``[material.NAME]`` (one table per material; ``type`` is required)
    ``type = "diffuse"``: ``albedo`` (number in [0, 1], default 0.5) or ``albedo_csv`` (a
    ``wavelength_nm,value`` CSV file, values in [0, 1], covering the wavelength bins from
    their first to their last edge).

    ``type = "conductor"``: a smooth metal mirror. ``material`` (required): a name of
    :meth:`scatterkit.materials.Material.resolve` (``"aluminium"``, ``"gold"``, ``"Ag"``, ...),
    a complex index (``"0.96+6.69i"``), a ``wavelength_nm,n,k`` CSV file, or ``"perfect"``
    (reflectance 1). Its data must cover the wavelength bins.

    ``type = "dielectric"``: a smooth interface (glass, water). ``ior`` (number > 0, default 1.5)
    or ``material`` (a name as above; the real part of its index at 550 nm is used), not both.
    ``medium`` (optional): the name of a ``[medium.NAME]`` that fills the inside of the shape;
    the shape must then be closed (box, sphere or closed mesh, not a rect).

    ``type = "diffractive"``: a measured rough surface. ``mode`` (``"wave"``, default, or
    ``"geometric"``). ``tables`` (a file or a list of files written by
    :func:`scatterkit.tables.brdf_table`; required in wave mode, optional in geometric mode).
    ``symmetry`` (``"isotropic"``, default: one table, rotated to any azimuth; ``"mirror"``:
    tables whose incidence azimuths ``phi_i`` lie in [0°, 90°], folded by the surface's mirror
    symmetries; ``"none"``: tables over [0°, 360°)). Geometric mode only (the slope-distribution
    BRDF of a height map): ``surface`` (height-map file; required unless the first table
    records the file it was computed from and that file exists), ``surface_z_unit`` and
    ``surface_pitch`` (strings passed to :func:`scatterkit.data_formats.read` as ``z_unit`` and
    ``pitch``, e.g. ``"nm"`` and ``"0.25um"``), ``conductor`` (the facets' material, as the
    ``material`` of a conductor, ``"perfect"`` included; required without tables, default the
    first table's material). The tables of one material must share their ``theta_i``,
    ``source_ratio`` and direction grids and differ in ``phi_i``.

``[medium.NAME]`` (optional)
    ``type = "rayleigh"`` (required): ``sigma_s_per_m`` (number >= 0, required, scattering
    coefficient in 1/m at the reference wavelength, scaling as :math:`\lambda^{-4}`),
    ``sigma_a_per_m`` (number >= 0, default 0, absorption in 1/m, independent of wavelength),
    ``reference_wavelength`` (length, default ``"550 nm"``, between 10 nm and 100 µm).

``[[object]]`` (zero or more)
    Common keys: ``shape`` (required, ``"rect"``, ``"box"``, ``"sphere"`` or ``"mesh"``),
    ``material`` (required, the name of a ``[material.NAME]``), ``coherence_radius`` (length
    > 0, optional: the radius of the secondary source the object becomes when it scatters
    diffusely; default its bounding sphere), ``tangent`` (direction, default ``[1, 0, 0]``, in
    world coordinates: the map x axis of a diffractive material, projected onto the surface).

    ``shape = "rect"``: ``center`` (length vector, required), ``size`` (two lengths > 0,
    required: along ``tangent`` and along ``normal x tangent``), ``normal`` (direction, default
    ``[0, 0, 1]``; ``tangent`` must not be parallel to it and is made orthogonal to it).

    ``shape = "box"``: ``center`` (required), ``size`` (three lengths > 0, required),
    ``rotate_z_deg`` (default 0, rotation about the vertical axis through the centre).

    ``shape = "sphere"``: ``center`` (required), ``radius`` (length > 0, required).

    ``shape = "mesh"``: ``file`` (required; OBJ, STL, PLY, OFF or GLB, read by trimesh),
    ``scale`` (default 1: a number multiplies the file's coordinates to give metres; a length
    such as ``"1 mm"`` is the size of one file unit), ``translate`` (length vector, default
    ``[0, 0, 0]``), ``rotate_z_deg`` (default 0; applied after ``scale``, before ``translate``),
    ``smooth`` (bool, default false: interpolate vertex normals).

Checks before rendering
-----------------------
Besides types, ranges, units and references, :func:`check_scene` reads every mesh, refuses a
medium inside an open shape, a camera inside a closed object or a source, a source sphere that
cuts an object's surface, and tables that are missing, are not scatterkit tables, or do not cover
what the scene needs:

* the scene's wavelength bins (their centres) must lie inside the table's wavelengths;
* the incidence angles :math:`\theta_i` from every source to sample points of each diffractive
  object must lie inside the table's :math:`\theta_i` grid, widened by half a grid step at each
  end. For a rect every sample point (corners, edges, centre) must; for boxes, spheres and
  meshes, which are lit at grazing incidence near every silhouette, at most 2 % of the
  irradiance the object receives may arrive outside;
* :math:`\rho/s` (source radius over distance) at every lit sample point must not be below the
  table's smallest ratio (more coherent light than tabulated). Ratios above the table's largest
  are accepted: the renderer clamps them, and the coherence is already lost there;
* with ``symmetry = "mirror"`` the incidence azimuths, folded into [0°, 90°], must lie inside
  the tables' ``phi_i`` (widened by half a step; a single table serves ±45°).

Occlusion is ignored by these checks (a point counts as lit when it faces the source).
"""

from __future__ import annotations

import difflib
import json
import math
import re
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any, NoReturn

import numpy as np

from ..errors import ScatterkitValueError
from ..spectra import SpectralSampling
from ..units import parse_length

__all__ = [
    "DEFAULT_WAVELENGTHS",
    "CameraSpec",
    "ConductorSpec",
    "DielectricSpec",
    "DiffractiveSpec",
    "DiffuseSpec",
    "MaterialSpec",
    "ObjectSpec",
    "RayleighSpec",
    "RenderSettings",
    "Scene",
    "SceneError",
    "SourceSpec",
    "check_scene",
    "load_scene",
]

Vec3 = tuple[float, float, float]

#: Default spectral bins of ``[render] wavelengths``.
DEFAULT_WAVELENGTHS = "400nm:700nm:16"

#: Largest fraction of an object's irradiance that may arrive outside a table's incidence or
#: azimuth coverage (boxes, spheres and meshes; rects must be covered everywhere).
MAX_UNCOVERED_FRACTION = 0.02


class SceneError(ScatterkitValueError):
    """A defect in a scene file; the one-line message names ``file:line``, the table and the key
    and says what is expected."""


# -- the dataclasses ---------------------------------------------------------------------------
@dataclass(frozen=True)
class RenderSettings:
    """The ``[render]`` table.

    Attributes
    ----------
    width, height : int
        Image size in pixels.
    spp : int
        Light paths per pixel.
    camera_spp : int
        Camera rays per pixel for emitters seen directly or through smooth surfaces.
    max_depth : int
        Path vertices.
    wavelengths : SpectralSampling
        Spectral bins (metres).
    seed : int
        Random seed.
    line : int
        Line of the ``[render]`` header (0 where the file has none).
    """

    width: int = 512
    height: int = 256
    spp: int = 16
    camera_spp: int = 4
    max_depth: int = 8
    wavelengths: SpectralSampling = field(
        default_factory=lambda: SpectralSampling.from_string(DEFAULT_WAVELENGTHS)
    )
    seed: int = 0
    line: int = 0


@dataclass(frozen=True)
class CameraSpec:
    """The ``[camera]`` table: a pinhole camera.

    Attributes
    ----------
    position, look_at : (3,) tuple of float
        Metres.
    up : (3,) tuple of float
        Unit up hint.
    fov_deg : float
        Horizontal field of view, degrees.
    line : int
        Line of the ``[camera]`` header.
    """

    position: Vec3
    look_at: Vec3
    up: Vec3
    fov_deg: float
    line: int = 0


@dataclass(frozen=True)
class SourceSpec:
    """One ``[[source]]``: a spherical Lambertian emitter.

    Attributes
    ----------
    name : str
        Unique name.
    position : (3,) tuple of float
        Centre, metres.
    radius_m : float
        Radius, metres (> 0).
    spectrum : str
        What :func:`scatterkit.spectra.resolve_spectrum` accepts; a CSV file as an absolute path.
    radiance : float
        Luminance :math:`Y` of the emitted radiance (relative units, > 0).
    line : int
        Line of the ``[[source]]`` header.
    """

    name: str
    position: Vec3
    radius_m: float
    spectrum: str
    radiance: float
    line: int = 0


@dataclass(frozen=True)
class DiffuseSpec:
    """A Lambertian material.

    Attributes
    ----------
    name : str
    albedo : float
        Reflectance in [0, 1]; with ``albedo_csv`` the mean of the file over the scene's bins.
    albedo_csv : Path or None
        Absolute path of a ``wavelength_nm,value`` file (the spectral albedo), if given.
    line : int
        Line of the ``[material.NAME]`` header.
    """

    name: str
    albedo: float
    albedo_csv: Path | None
    line: int = 0


@dataclass(frozen=True)
class ConductorSpec:
    """A smooth conductor: ``material`` is a Material.resolve spec (CSV absolute) or
    ``"perfect"``."""

    name: str
    material: str
    line: int = 0


@dataclass(frozen=True)
class DielectricSpec:
    """A smooth dielectric of real index ``ior``, optionally filled with the named ``medium``."""

    name: str
    ior: float
    medium: str | None
    line: int = 0


@dataclass(frozen=True)
class DiffractiveSpec:
    """A measured surface from scatterkit tables (wave mode) or a height map (geometric mode).

    Attributes
    ----------
    name : str
        Material name.
    tables : tuple of Path
        Absolute paths of the table files (may be empty in geometric mode).
    symmetry : str
        ``"isotropic"``, ``"mirror"`` or ``"none"``.
    mode : str
        ``"wave"`` or ``"geometric"``.
    surface : Path or None
        Absolute path of the height map (geometric mode).
    surface_z_unit, surface_pitch : str or None
        Read options of the height map.
    conductor : str or None
        Facet material of the geometric mode (None: the table's).
    line : int
        Line of the ``[material.NAME]`` header.
    """

    name: str
    tables: tuple[Path, ...]
    symmetry: str
    mode: str
    surface: Path | None
    surface_z_unit: str | None
    surface_pitch: str | None
    conductor: str | None
    line: int = 0


MaterialSpec = DiffuseSpec | ConductorSpec | DielectricSpec | DiffractiveSpec


@dataclass(frozen=True)
class RayleighSpec:
    """A Rayleigh-scattering medium: ``sigma_s_per_m`` (1/m) at ``reference_wavelength_m``
    scaling as :math:`\\lambda^{-4}`, and a grey absorption ``sigma_a_per_m`` (1/m)."""

    name: str
    sigma_s_per_m: float
    sigma_a_per_m: float
    reference_wavelength_m: float
    line: int = 0


@dataclass(frozen=True)
class ObjectSpec:
    """One ``[[object]]``; keys that do not apply to the shape keep their defaults.

    Attributes
    ----------
    shape : str
        ``"rect"``, ``"box"``, ``"sphere"`` or ``"mesh"``.
    material : str
        Name of the material.
    center : (3,) tuple of float or None
        Metres (rect, box, sphere).
    size : tuple of float or None
        Metres: (a, b) for a rect, (a, b, c) for a box.
    radius : float or None
        Sphere radius, metres.
    normal : (3,) tuple of float
        Unit normal of a rect.
    tangent : (3,) tuple of float
        Unit map x axis, world coordinates (for a rect: orthogonal to the normal).
    rotate_z_rad : float
        Rotation about z of a box or mesh, radians.
    file : Path or None
        Absolute mesh path.
    scale : float
        Mesh scale to metres.
    translate : (3,) tuple of float
        Mesh translation, metres.
    smooth : bool
        Interpolated mesh normals.
    coherence_radius_m : float or None
        Secondary-source radius, metres (None: bounding sphere).
    line : int
        Line of the ``[[object]]`` header.
    """

    shape: str
    material: str
    center: Vec3 | None = None
    size: tuple[float, ...] | None = None
    radius: float | None = None
    normal: Vec3 = (0.0, 0.0, 1.0)
    tangent: Vec3 = (1.0, 0.0, 0.0)
    rotate_z_rad: float = 0.0
    file: Path | None = None
    scale: float = 1.0
    translate: Vec3 = (0.0, 0.0, 0.0)
    smooth: bool = False
    coherence_radius_m: float | None = None
    line: int = 0


@dataclass(frozen=True)
class Scene:
    """A validated scene.

    Attributes
    ----------
    settings : RenderSettings
    camera : CameraSpec
    sources : tuple of SourceSpec
    materials : Mapping of str to MaterialSpec
        In file order.
    media : Mapping of str to RayleighSpec
    objects : tuple of ObjectSpec
    path : Path or None
        The scene file as given to :func:`load_scene` (used in messages).
    key_lines : Mapping
        Line of each key, keyed by its TOML path (``("object", 1, "material")``); used for the
        messages of :func:`check_scene`.
    """

    settings: RenderSettings
    camera: CameraSpec
    sources: tuple[SourceSpec, ...]
    materials: Mapping[str, MaterialSpec]
    media: Mapping[str, RayleighSpec]
    objects: tuple[ObjectSpec, ...]
    path: Path | None = None
    key_lines: Mapping[tuple, int] = field(
        default_factory=lambda: MappingProxyType({}), repr=False, compare=False
    )


# -- line numbers ------------------------------------------------------------------------------
_ONE_KEY = r"""(?:[A-Za-z0-9_-]+|"(?:[^"\\]|\\.)*"|'[^']*')"""
_DOTTED = rf"{_ONE_KEY}(?:\s*\.\s*{_ONE_KEY})*"
_HEADER_RE = re.compile(rf"^\s*(\[\[|\[)\s*({_DOTTED})\s*(\]\]|\])")
_ASSIGN_RE = re.compile(rf"^\s*({_DOTTED})\s*=")
_INLINE_KEY_RE = re.compile(rf"[{{,]\s*({_DOTTED})\s*=")
_KEY_PART_RE = re.compile(_ONE_KEY)


def _split_key(text: str) -> tuple[str, ...]:
    parts = []
    for m in _KEY_PART_RE.finditer(text):
        p = m.group(0)
        if p.startswith('"'):
            try:
                p = json.loads(p)
            except ValueError:
                p = p[1:-1]
        elif p.startswith("'"):
            p = p[1:-1]
        parts.append(p)
    return tuple(parts)


def _scan_line(line: str, state: tuple[str | None, int]) -> tuple[str | None, int]:
    """Carry (open multi-line string delimiter, bracket depth) across one line."""
    ml, depth = state
    i, n = 0, len(line)
    while i < n:
        if ml is not None:
            j = line.find(ml, i)
            while ml == '"""' and j > 0 and (len(line[:j]) - len(line[:j].rstrip("\\"))) % 2:
                j = line.find(ml, j + 1)
            if j < 0:
                return ml, depth
            i, ml = j + 3, None
            continue
        c = line[i]
        if c == "#":
            break
        if line.startswith('"""', i) or line.startswith("'''", i):
            ml, i = line[i : i + 3], i + 3
            continue
        if c == '"':
            i += 1
            while i < n and line[i] != '"':
                i += 2 if line[i] == "\\" else 1
            i += 1
            continue
        if c == "'":
            j = line.find("'", i + 1)
            i = n if j < 0 else j + 1
            continue
        if c in "[{":
            depth += 1
        elif c in "]}":
            depth = max(0, depth - 1)
        i += 1
    return ml, depth


def _resolve_header(names: Sequence[str], arrays: Mapping[tuple, int]) -> tuple:
    out: list[Any] = []
    for name in names:
        out.append(name)
        count = arrays.get(tuple(out))
        if count:
            out.append(count - 1)
    return tuple(out)


def _key_lines(text: str) -> dict[tuple, int]:
    """Map TOML paths (table names, array indices, keys) to the line that defines them.

    Headers (``[a.b]``, ``[[a]]``), ``key = value`` and dotted-key lines and the keys of
    one-line inline tables are found; lines inside multi-line strings and arrays are skipped.
    """
    lines: dict[tuple, int] = {}
    arrays: dict[tuple, int] = {}
    current: tuple = ()

    def add(path: tuple, no: int) -> None:
        for k in range(1, len(path) + 1):
            lines.setdefault(path[:k], no)

    state: tuple[str | None, int] = (None, 0)
    for no, raw in enumerate(text.splitlines(), start=1):
        if state == (None, 0):
            m = _HEADER_RE.match(raw)
            if m and (m.group(1) == "[[") == (m.group(3) == "]]"):
                names = _split_key(m.group(2))
                if m.group(1) == "[[":
                    base = (*_resolve_header(names[:-1], arrays), names[-1])
                    arrays[base] = arrays.get(base, 0) + 1
                    current = (*base, arrays[base] - 1)
                else:
                    current = _resolve_header(names, arrays)
                add(current, no)
            else:
                m = _ASSIGN_RE.match(raw)
                if m:
                    key = current + _split_key(m.group(1))
                    add(key, no)
                    rest = raw[m.end() :]
                    if rest.lstrip().startswith("{"):
                        for k in _INLINE_KEY_RE.finditer(rest):
                            add(key + _split_key(k.group(1)), no)
        state = _scan_line(raw, state)
    return lines


def _find_line(lines: Mapping[tuple, int], path: tuple, fallback: int = 1) -> int:
    for k in range(len(path), 0, -1):
        if path[:k] in lines:
            return lines[path[:k]]
    return fallback or 1


# -- message helpers ---------------------------------------------------------------------------
_NO_VALUE = object()
_REQUIRED = object()
_UNITS = '(a number in metres or a string with a unit such as "2 cm")'
_LENGTH = f"a length {_UNITS}"


def _fmt(value: Any) -> str:
    if isinstance(value, bool):
        text = "true" if value else "false"
    elif isinstance(value, str):
        text = json.dumps(value, ensure_ascii=False)
    elif isinstance(value, list | tuple):
        text = "[" + ", ".join(_fmt(v) for v in value) + "]"
    elif isinstance(value, dict):
        text = "{" + ", ".join(f"{k} = {_fmt(v)}" for k, v in value.items()) + "}"
    elif isinstance(value, Path):
        text = json.dumps(str(value), ensure_ascii=False)
    else:
        text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def _suggest(word: str, choices: Sequence[str]) -> str:
    close = difflib.get_close_matches(str(word), list(choices), n=1, cutoff=0.6)
    return f"; did you mean {close[0]!r}?" if close else ""


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _quote_name(name: str) -> str:
    return name if re.fullmatch(r"[A-Za-z0-9_-]+", name) else json.dumps(name)


class _Table:
    """One TOML table being validated: its data, TOML path, label for messages and base dir."""

    def __init__(self, file: str, lines: Mapping[tuple, int], path: tuple, label: str,
                 data: Mapping[str, Any], base: Path) -> None:
        self.file, self.lines, self.path, self.label = file, lines, path, label
        self.data, self.base = data, base

    @property
    def header_line(self) -> int:
        return _find_line(self.lines, self.path)

    def fail(self, key: str | None, text: str, value: Any = _NO_VALUE) -> NoReturn:
        line = _find_line(self.lines, self.path + ((key,) if key else ()))
        where = f"{self.file}:{line}: {self.label}"
        if key is not None:
            where += f": key '{key}'"
            if value is not _NO_VALUE:
                where += f" = {_fmt(value)}"
        raise SceneError(f"{where}: {text}")

    def check_keys(self, allowed: Sequence[str]) -> None:
        for key in self.data:
            if key not in allowed:
                self.fail(key, f"unknown key{_suggest(key, allowed)} (valid keys here: "
                          f"{', '.join(allowed)})")

    def get(self, key: str, default: Any) -> Any:
        if key in self.data:
            return self.data[key]
        if default is _REQUIRED:
            return _REQUIRED
        return default

    def _missing(self, key: str, expected: str) -> NoReturn:
        self.fail(key, f"is missing: expected {expected}")

    # typed readers; ``default`` is returned as is (not validated) when the key is absent
    def integer(self, key: str, default: Any, *, lo: int) -> int:
        v = self.get(key, default)
        if v is _REQUIRED:
            self._missing(key, f"an integer >= {lo}")
        if key in self.data and not (isinstance(v, int) and not isinstance(v, bool) and v >= lo):
            self.fail(key, f"expected an integer >= {lo}", v)
        return int(v)

    def number(self, key: str, default: Any, *, lo: float | None = None,
               hi: float | None = None, lo_open: bool = False, hi_open: bool = False,
               what: str = "a number") -> float:
        v = self.get(key, default)
        lo_s = "" if lo is None else ("(" if lo_open else "[") + f"{lo:g}"
        hi_s = "" if hi is None else f"{hi:g}" + (")" if hi_open else "]")
        if lo is not None and hi is not None:
            rng = f" in {lo_s}, {hi_s}"
        elif lo is not None:
            rng = f" {'>' if lo_open else '>='} {lo:g}"
        elif hi is not None:
            rng = f" {'<' if hi_open else '<='} {hi:g}"
        else:
            rng = ""
        if v is _REQUIRED:
            self._missing(key, what + rng)
        if key not in self.data:
            return v
        if not _is_number(v) or not math.isfinite(v):
            self.fail(key, f"expected {what}{rng}", v)
        x = float(v)
        if lo is not None and (x < lo or (lo_open and x == lo)):
            self.fail(key, f"expected {what}{rng}", v)
        if hi is not None and (x > hi or (hi_open and x == hi)):
            self.fail(key, f"expected {what}{rng}", v)
        return x

    def boolean(self, key: str, default: bool) -> bool:
        v = self.get(key, default)
        if not isinstance(v, bool):
            self.fail(key, "expected true or false", v)
        return v

    def string(self, key: str, default: Any, *, choices: Sequence[str] | None = None,
               what: str = "a string") -> Any:
        v = self.get(key, default)
        if v is _REQUIRED:
            exp = f"one of {', '.join(json.dumps(c) for c in choices)}" if choices else what
            self._missing(key, exp)
        if key not in self.data:
            return v
        if not isinstance(v, str):
            self.fail(key, f"expected {what}", v)
        if choices is not None and v not in choices:
            self.fail(key, f"expected one of {', '.join(json.dumps(c) for c in choices)}"
                      f"{_suggest(v, choices)}", v)
        return v

    def _length_value(self, key: str, v: Any, shown: Any) -> float:
        if _is_number(v):
            x = float(v)
        elif isinstance(v, str):
            try:
                x = parse_length(v)
            except ScatterkitValueError as exc:
                self.fail(key, f"{exc} (a bare number is metres)", shown)
        else:
            self.fail(key, f"expected {_LENGTH}", shown)
        if not math.isfinite(x):
            self.fail(key, f"expected a finite length {_UNITS}", shown)
        return x

    def length(self, key: str, default: Any, *, positive: bool = True,
               lo: float | None = None, hi: float | None = None) -> Any:
        v = self.get(key, default)
        if v is _REQUIRED:
            self._missing(key, f"a length{' > 0' if positive else ''} {_UNITS}")
        if key not in self.data:
            return v
        x = self._length_value(key, v, v)
        if positive and not x > 0:
            self.fail(key, f"expected a length > 0 {_UNITS}", v)
        if (lo is not None and x < lo) or (hi is not None and x > hi):
            self.fail(key, f"expected a length between {lo:g} m and {hi:g} m {_UNITS}", v)
        return x

    def lengths(self, key: str, default: Any, *, n: int, positive: bool = False) -> Any:
        v = self.get(key, default)
        kind = "lengths > 0" if positive else "lengths"
        exp = (f"[{', '.join(['x'] * n)}], {n} {kind} (numbers in metres or strings with "
               'units such as "2 cm")')
        if v is _REQUIRED:
            self._missing(key, exp)
        if key not in self.data:
            return v
        if not isinstance(v, list) or len(v) != n:
            self.fail(key, f"expected {exp}", v)
        out = tuple(self._length_value(key, x, v) for x in v)
        if positive and not all(x > 0 for x in out):
            self.fail(key, f"expected {exp}", v)
        return out

    def direction(self, key: str, default: Any) -> Vec3:
        v = self.get(key, default)
        exp = "a direction, three numbers [x, y, z] not all zero"
        if v is _REQUIRED:
            self._missing(key, exp)
        if key not in self.data:
            return v
        if not (isinstance(v, list) and len(v) == 3 and all(_is_number(x) for x in v)):
            self.fail(key, f"expected {exp}", v)
        a = np.asarray(v, dtype=float)
        norm = float(np.linalg.norm(a))
        if not (math.isfinite(norm) and norm > 0):
            self.fail(key, f"expected {exp}", v)
        return _vec(a / norm)

    def file_path(self, key: str, default: Any, *, what: str, value: Any = _NO_VALUE) -> Any:
        v = self.get(key, default) if value is _NO_VALUE else value
        if v is _REQUIRED:
            self._missing(key, f"a path to {what}")
        if v is None:
            return None
        if not isinstance(v, str) or not v.strip():
            self.fail(key, f"expected a path to {what} (a string)", v)
        p = Path(v).expanduser()
        if not p.is_absolute():
            p = self.base / p
        p = p.resolve()
        if not p.is_file():
            why = "is a folder" if p.is_dir() else "does not exist"
            self.fail(key, f"{p} {why}; expected {what} (relative paths are taken from the "
                      "scene file's folder)", v)
        return p


def _m(v: Sequence[float]) -> str:
    return "(" + ", ".join(f"{x:.4g}" for x in v) + ") m"


def _vec(a: Any) -> Vec3:
    x, y, z = (float(c) for c in np.asarray(a, dtype=float).reshape(3))
    return (x, y, z)


# -- parsing -----------------------------------------------------------------------------------
_TOP = ("render", "camera", "source", "material", "medium", "object")
_RENDER_KEYS = ("width", "height", "spp", "camera_spp", "max_depth", "wavelengths", "seed")
_CAMERA_KEYS = ("position", "look_at", "up", "fov_deg")
_SOURCE_KEYS = ("name", "position", "radius", "spectrum", "radiance")
_MATERIAL_TYPES = ("diffuse", "conductor", "dielectric", "diffractive")
_MATERIAL_KEYS = {
    "diffuse": ("type", "albedo", "albedo_csv"),
    "conductor": ("type", "material"),
    "dielectric": ("type", "ior", "material", "medium"),
    "diffractive": ("type", "tables", "symmetry", "mode", "surface", "surface_z_unit",
                    "surface_pitch", "conductor"),
}
_MEDIUM_KEYS = ("type", "sigma_s_per_m", "sigma_a_per_m", "reference_wavelength")
_SHAPES = ("rect", "box", "sphere", "mesh")
_COMMON_OBJECT_KEYS = ("shape", "material", "coherence_radius", "tangent")
_SHAPE_KEYS = {
    "rect": ("center", "size", "normal"),
    "box": ("center", "size", "rotate_z_deg"),
    "sphere": ("center", "radius"),
    "mesh": ("file", "scale", "translate", "rotate_z_deg", "smooth"),
}


class _Parser:
    def __init__(self, file: str, text: str, data: dict[str, Any], base: Path) -> None:
        self.file, self.data, self.base = file, data, base
        self.lines = _key_lines(text)

    def table(self, path: tuple, label: str, data: Any) -> _Table:
        t = _Table(self.file, self.lines, path, label, {}, self.base)
        if not isinstance(data, dict):
            t.fail(None, f"expected a table {label}, got {_fmt(data)}")
        t.data = data
        return t

    def named_tables(self, key: str) -> dict[str, Any]:
        value = self.data.get(key, {})
        if not isinstance(value, dict):
            t = _Table(self.file, self.lines, (key,), f"[{key}]", {}, self.base)
            t.fail(None, f"expected tables [{key}.NAME], got {key} = {_fmt(value)}")
        return value

    def array_tables(self, key: str) -> list[Any]:
        value = self.data.get(key, [])
        if not isinstance(value, list):
            t = _Table(self.file, self.lines, (key,), f"[{key}]", {}, self.base)
            t.fail(None, f"expected an array of tables [[{key}]], one per {key}")
        return value

    # ---------------------------------------------------------------------------------------
    def parse(self) -> Scene:
        top = _Table(self.file, self.lines, (), "scene", self.data, self.base)
        for key in self.data:
            if key not in _TOP:
                top.fail(key, f"unknown table{_suggest(key, _TOP)} (valid tables: "
                         f"{', '.join(_TOP)})")
        settings = self.render()
        camera = self.camera()
        sources = self.sources(settings.wavelengths)
        media = self.media()
        materials = self.materials(settings.wavelengths, media)
        objects = self.objects(materials)
        return Scene(settings, camera, sources, MappingProxyType(materials),
                     MappingProxyType(media), objects, Path(self.file),
                     MappingProxyType(dict(self.lines)))

    def render(self) -> RenderSettings:
        t = self.table(("render",), "[render]", self.data.get("render", {}))
        t.check_keys(_RENDER_KEYS)
        text = t.string("wavelengths", DEFAULT_WAVELENGTHS,
                        what='a spectral sampling "START:STOP:N" such as "400nm:700nm:16"')
        try:
            sampling = SpectralSampling.from_string(text)
        except ScatterkitValueError as exc:
            t.fail("wavelengths", f'{exc}; expected "START:STOP:N" such as "400nm:700nm:16"',
                   text)
        if sampling.edges_m[0] < 360e-9 - 1e-15 or sampling.edges_m[-1] > 830e-9 + 1e-15:
            t.fail("wavelengths", "the bins must lie inside 360-830 nm (the CIE colour-matching "
                   f"functions); they span {sampling.edges_m[0] * 1e9:.4g}-"
                   f"{sampling.edges_m[-1] * 1e9:.4g} nm", text)
        return RenderSettings(
            width=t.integer("width", 512, lo=1),
            height=t.integer("height", 256, lo=1),
            spp=t.integer("spp", 16, lo=1),
            camera_spp=t.integer("camera_spp", 4, lo=1),
            max_depth=t.integer("max_depth", 8, lo=1),
            wavelengths=sampling,
            seed=t.integer("seed", 0, lo=0),
            line=self.lines.get(("render",), 0),
        )

    def camera(self) -> CameraSpec:
        if "camera" not in self.data:
            raise SceneError(f"{self.file}:1: the scene has no [camera] table; expected one "
                             "with position, look_at and fov_deg")
        t = self.table(("camera",), "[camera]", self.data["camera"])
        t.check_keys(_CAMERA_KEYS)
        pos = np.asarray(t.lengths("position", _REQUIRED, n=3))
        look = np.asarray(t.lengths("look_at", _REQUIRED, n=3))
        up = np.asarray(t.direction("up", (0.0, 0.0, 1.0)))
        fov = t.number("fov_deg", _REQUIRED, lo=0.0, hi=170.0, lo_open=True, hi_open=True,
                       what="a horizontal field of view in degrees")
        view = look - pos
        dist = float(np.linalg.norm(view))
        if not dist > 0:
            t.fail("look_at", "must differ from the camera position", t.data["look_at"])
        if float(np.linalg.norm(np.cross(view / dist, up))) < 1e-6:
            t.fail("up", "is parallel to the view direction (look_at - position); give an up "
                   "direction across it", t.data.get("up", [0, 0, 1]))
        return CameraSpec(_vec(pos), _vec(look), _vec(up), fov, t.header_line)

    def _spectrum(self, t: _Table, sampling: SpectralSampling) -> str:
        from ..spectra import resolve_spectrum, spectral_values

        raw = t.get("spectrum", "D65")
        if _is_number(raw):
            text = f"{float(raw):g}K"
            spec: Any = float(raw)
        elif isinstance(raw, str) and raw.strip():
            if raw.strip().lower().endswith(".csv"):
                path = t.file_path("spectrum", None, what="a wavelength_nm,value CSV file",
                                   value=raw.strip())
                text, spec = str(path), path
            else:
                text = spec = raw.strip()
        else:
            t.fail("spectrum", 'expected an illuminant name ("D65"), "blackbody:3000K", a '
                   "temperature in kelvin or a CSV file", raw)
        try:
            resolve_spectrum(spec)
            values = spectral_values(sampling, spec)
        except (ScatterkitValueError, OSError) as exc:
            t.fail("spectrum", f"{exc}", raw)
        if not float(np.sum(values)) > 0:
            t.fail("spectrum", "is zero over the wavelength bins of [render] wavelengths", raw)
        return text

    def sources(self, sampling: SpectralSampling) -> tuple[SourceSpec, ...]:
        items = self.array_tables("source")
        if not items:
            raise SceneError(f"{self.file}:1: the scene has no [[source]]; expected at least "
                             "one with position and radius")
        out: list[SourceSpec] = []
        names: dict[str, int] = {}
        for i, item in enumerate(items):
            name_raw = item.get("name") if isinstance(item, dict) else None
            label = f"[[source]] #{i + 1}"
            if isinstance(name_raw, str):
                label += f" ({json.dumps(name_raw)})"
            t = self.table(("source", i), label, item)
            t.check_keys(_SOURCE_KEYS)
            name = t.string("name", f"source{i + 1}", what="a name")
            if not name.strip():
                t.fail("name", "expected a non-empty name", name)
            if name in names:
                t.fail("name", f"source name already used by [[source]] #{names[name] + 1}",
                       name)
            names[name] = i
            pos = t.lengths("position", _REQUIRED, n=3)
            radius = t.length("radius", _REQUIRED)
            spectrum = self._spectrum(t, sampling)
            radiance = t.number("radiance", 1.0, lo=0.0, lo_open=True,
                                what="a relative luminance")
            out.append(SourceSpec(name, pos, radius, spectrum, radiance, t.header_line))
        return tuple(out)

    def media(self) -> dict[str, RayleighSpec]:
        out: dict[str, RayleighSpec] = {}
        for name, item in self.named_tables("medium").items():
            t = self.table(("medium", name), f"[medium.{_quote_name(name)}]", item)
            t.string("type", _REQUIRED, choices=("rayleigh",))
            t.check_keys(_MEDIUM_KEYS)
            out[name] = RayleighSpec(
                name,
                t.number("sigma_s_per_m", _REQUIRED, lo=0.0,
                         what="a scattering coefficient in 1/m"),
                t.number("sigma_a_per_m", 0.0, lo=0.0, what="an absorption coefficient in 1/m"),
                t.length("reference_wavelength", 550e-9, lo=1e-8, hi=1e-4),
                t.header_line,
            )
        return out

    def _check_index_data(self, t: _Table, key: str, spec: str,
                          sampling: SpectralSampling) -> None:
        from ..materials import Material

        try:
            Material.resolve(spec).index(sampling.wavelengths_m)
        except (ScatterkitValueError, OSError) as exc:
            t.fail(key, f"{exc}", t.data.get(key, spec))

    def _index_spec(self, t: _Table, key: str, what: str) -> str:
        raw = t.get(key, _REQUIRED)
        if _is_number(raw):
            return repr(float(raw))
        if not isinstance(raw, str) or not raw.strip():
            t.fail(key, f"expected {what}", raw)
        if raw.strip().lower().endswith(".csv"):
            return str(t.file_path(key, None, what="a wavelength_nm,n,k CSV file",
                                   value=raw.strip()))
        return raw.strip()

    def materials(self, sampling: SpectralSampling,
                  media: Mapping[str, RayleighSpec]) -> dict[str, MaterialSpec]:
        out: dict[str, MaterialSpec] = {}
        names = ('a material name such as "aluminium", a complex index such as "0.96+6.69i" '
                 "or a wavelength_nm,n,k CSV file")
        for name, item in self.named_tables("material").items():
            t = self.table(("material", name), f"[material.{_quote_name(name)}]", item)
            kind = t.string("type", _REQUIRED, choices=_MATERIAL_TYPES)
            t.check_keys(_MATERIAL_KEYS[kind])
            line = t.header_line
            if kind == "diffuse":
                out[name] = self._diffuse(t, name, sampling)
            elif kind == "conductor":
                if "material" not in t.data:
                    t._missing("material", f'{names}, or "perfect"')
                spec = self._index_spec(t, "material", f'{names}, or "perfect"')
                if spec.lower() != "perfect":
                    self._check_index_data(t, "material", spec, sampling)
                else:
                    spec = "perfect"
                out[name] = ConductorSpec(name, spec, line)
            elif kind == "dielectric":
                out[name] = self._dielectric(t, name, names, media)
            else:
                out[name] = self._diffractive(t, name, names, sampling)
        return out

    def _diffuse(self, t: _Table, name: str, sampling: SpectralSampling) -> DiffuseSpec:
        if "albedo" in t.data and "albedo_csv" in t.data:
            t.fail("albedo_csv", "give either albedo or albedo_csv, not both")
        albedo = t.number("albedo", 0.5, lo=0.0, hi=1.0, what="an albedo")
        csv = t.file_path("albedo_csv", None, what="a wavelength_nm,value CSV file")
        if csv is not None:
            from ..spectra import _read_csv_columns

            try:
                wl_nm, (values,) = _read_csv_columns(csv, 2)
            except (ScatterkitValueError, OSError, UnicodeDecodeError) as exc:
                t.fail("albedo_csv", f"{exc}", t.data["albedo_csv"])
            if not (np.all(np.isfinite(values)) and np.all((values >= 0) & (values <= 1))):
                t.fail("albedo_csv", "the albedo values must lie in [0, 1]",
                       t.data["albedo_csv"])
            edges = sampling.edges_m * 1e9
            if edges[0] < wl_nm[0] - 1e-6 or edges[-1] > wl_nm[-1] + 1e-6:
                t.fail("albedo_csv", f"covers {wl_nm[0]:.4g}-{wl_nm[-1]:.4g} nm; the "
                       f"wavelength bins span {edges[0]:.4g}-{edges[-1]:.4g} nm",
                       t.data["albedo_csv"])
            albedo = float(np.mean(np.interp(sampling.wavelengths_m * 1e9, wl_nm, values)))
        return DiffuseSpec(name, albedo, csv, t.header_line)

    def _dielectric(self, t: _Table, name: str, names: str,
                    media: Mapping[str, RayleighSpec]) -> DielectricSpec:
        from ..materials import Material

        if "ior" in t.data and "material" in t.data:
            t.fail("material", "give either ior or material, not both")
        ior = t.number("ior", 1.5, lo=0.0, lo_open=True, what="a refractive index")
        if "material" in t.data:
            spec = self._index_spec(t, "material", names)
            try:
                ior = float(np.real(Material.resolve(spec).index(550e-9)))
            except (ScatterkitValueError, OSError) as exc:
                t.fail("material", f"{exc} (a dielectric uses the index at 550 nm)",
                       t.data["material"])
        medium = t.string("medium", None, what="the name of a [medium.NAME] table")
        if medium is not None and medium not in media:
            known = ", ".join(media) or "none defined"
            t.fail("medium", f"no [medium.{_quote_name(medium)}] in the scene"
                   f"{_suggest(medium, list(media))} (media: {known})", medium)
        return DielectricSpec(name, ior, medium, t.header_line)

    def _diffractive(self, t: _Table, name: str, names: str,
                     sampling: SpectralSampling) -> DiffractiveSpec:
        mode = t.string("mode", "wave", choices=("wave", "geometric"))
        symmetry = t.string("symmetry", "isotropic", choices=("isotropic", "mirror", "none"))
        raw = t.get("tables", [])
        items = [raw] if isinstance(raw, str) else raw
        if not isinstance(items, list) or not all(isinstance(x, str) for x in items):
            t.fail("tables", "expected a table file or a list of table files (strings)", raw)
        if mode == "wave" and not items:
            t._missing("tables", 'scatterkit table files (a string or a list), required with '
                       'mode = "wave"')
        tables = tuple(t.file_path("tables", None, what="a scatterkit table file (.nc)",
                                   value=x) for x in items)
        if len(set(tables)) != len(tables):
            t.fail("tables", "lists the same file twice", raw)
        if symmetry == "isotropic" and len(tables) > 1:
            t.fail("tables", 'symmetry = "isotropic" uses one table; give one, or set '
                   'symmetry = "mirror" or "none" for tables at several azimuths', raw)
        surface = z_unit = pitch = conductor = None
        if mode == "wave":
            for key in ("surface", "surface_z_unit", "surface_pitch", "conductor"):
                if key in t.data:
                    t.fail(key, 'is used only with mode = "geometric"', t.data[key])
        else:
            surface = t.file_path("surface", None if tables else _REQUIRED,
                                  what="a height-map file")
            z_unit = t.string("surface_z_unit", None, what='a unit string such as "nm"')
            pitch = t.string("surface_pitch", None,
                             what='a pitch string such as "0.25um" or "0.25um,0.5um"')
            if z_unit is not None:
                from ..units import length_unit_factor

                try:
                    length_unit_factor(z_unit)
                except ScatterkitValueError as exc:
                    t.fail("surface_z_unit", f"{exc}", z_unit)
            if pitch is not None:
                from ..units import parse_length_pair

                try:
                    parse_length_pair(pitch)
                except ScatterkitValueError as exc:
                    t.fail("surface_pitch", f"{exc}", pitch)
            if "conductor" in t.data:
                conductor = self._index_spec(t, "conductor", f'{names}, or "perfect"')
                if conductor.lower() == "perfect":
                    conductor = "perfect"
                else:
                    self._check_index_data(t, "conductor", conductor, sampling)
            elif not tables:
                t._missing("conductor", f'{names}, or "perfect" (the facets\' material; or '
                           "give a table to take it from)")
        return DiffractiveSpec(name, tables, symmetry, mode, surface, z_unit, pitch, conductor,
                               t.header_line)

    def objects(self, materials: Mapping[str, MaterialSpec]) -> tuple[ObjectSpec, ...]:
        out: list[ObjectSpec] = []
        for i, item in enumerate(self.array_tables("object")):
            shape_raw = item.get("shape") if isinstance(item, dict) else None
            label = f"[[object]] #{i + 1}"
            if isinstance(shape_raw, str):
                label += f" (shape {json.dumps(shape_raw)})"
            t = self.table(("object", i), label, item)
            shape = t.string("shape", _REQUIRED, choices=_SHAPES)
            t.check_keys(_COMMON_OBJECT_KEYS + _SHAPE_KEYS[shape])
            material = t.string("material", _REQUIRED, what="the name of a [material.NAME]")
            if material not in materials:
                known = ", ".join(materials) or "none defined"
                t.fail("material", f"no [material.{_quote_name(material)}] in the scene"
                       f"{_suggest(material, list(materials))} (materials: {known})", material)
            kw: dict[str, Any] = {
                "coherence_radius_m": t.length("coherence_radius", None),
                "tangent": t.direction("tangent", (1.0, 0.0, 0.0)),
                "line": t.header_line,
            }
            if shape in ("rect", "box", "sphere"):
                kw["center"] = t.lengths("center", _REQUIRED, n=3)
            if shape == "rect":
                kw["size"] = t.lengths("size", _REQUIRED, n=2, positive=True)
                n = np.asarray(t.direction("normal", (0.0, 0.0, 1.0)))
                tan = np.asarray(kw["tangent"])
                tan = tan - float(tan @ n) * n
                if float(np.linalg.norm(tan)) < 1e-6:
                    key = "tangent" if "tangent" in t.data else "normal"
                    t.fail(key, "the rect's tangent (default [1, 0, 0]) is parallel to its "
                           "normal; give a tangent across the normal",
                           t.data.get(key, [1, 0, 0]))
                kw["normal"] = _vec(n)
                kw["tangent"] = _vec(tan / np.linalg.norm(tan))
            elif shape == "box":
                kw["size"] = t.lengths("size", _REQUIRED, n=3, positive=True)
                kw["rotate_z_rad"] = math.radians(t.number("rotate_z_deg", 0.0,
                                                           what="an angle in degrees"))
            elif shape == "sphere":
                kw["radius"] = t.length("radius", _REQUIRED)
            else:
                kw["file"] = t.file_path("file", _REQUIRED,
                                         what="a mesh file (OBJ, STL, PLY, OFF or GLB)")
                scale = t.get("scale", 1.0)
                if isinstance(scale, str):
                    kw["scale"] = t.length("scale", 1.0)
                else:
                    kw["scale"] = t.number("scale", 1.0, lo=0.0, lo_open=True,
                                           what='a scale factor (or a unit length such as '
                                           '"1 mm")')
                kw["translate"] = t.lengths("translate", (0.0, 0.0, 0.0), n=3)
                kw["rotate_z_rad"] = math.radians(t.number("rotate_z_deg", 0.0,
                                                           what="an angle in degrees"))
                kw["smooth"] = t.boolean("smooth", False)
            out.append(ObjectSpec(shape, material, **kw))
        return tuple(out)


def _syntax_line(message: str, text: str) -> int:
    m = re.search(r"at line (\d+)", message)
    if m:
        return int(m.group(1))
    return max(1, len(text.splitlines()))


def load_scene(path: str | Path, *, check: bool = True) -> Scene:
    """Read and validate a scene file.

    Parameters
    ----------
    path : str or Path
        The TOML scene file (see the module docstring for the format).
    check : bool
        Also run :func:`check_scene` (meshes, tables, camera and source placement); default
        True.

    Returns
    -------
    Scene
        Frozen dataclasses, SI units (metres, radians), absolute file paths.

    Raises
    ------
    SceneError
        For any defect, with one line naming ``file:line``, the table and the key.
    """
    p = Path(path)
    file = str(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SceneError(f"{file}: no such scene file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SceneError(f"{file}: cannot read the scene file: {exc}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(f"{file}:{_syntax_line(str(exc), text)}: TOML syntax error: {exc}"
                         ) from None
    scene = _Parser(file, text, data, p.resolve().parent).parse()
    if check:
        check_scene(scene)
    return scene


# -- checks across tables ----------------------------------------------------------------------
def _object_label(i: int, obj: ObjectSpec) -> str:
    return f'[[object]] #{i + 1} (shape "{obj.shape}")'


def _fibonacci_sphere(n: int) -> np.ndarray:
    k = np.arange(n) + 0.5
    z = 1.0 - 2.0 * k / n
    r = np.sqrt(np.clip(1.0 - z * z, 0.0, None))
    phi = k * math.pi * (3.0 - math.sqrt(5.0))
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def _bary(m: int = 4) -> np.ndarray:
    return np.array([(i, j, m - i - j) for i in range(m + 1) for j in range(m + 1 - i)],
                    dtype=float) / m


def _rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class _Samples:
    """Sample points of an object for the coverage checks."""

    def __init__(self, points: np.ndarray, normals: np.ndarray, weights: np.ndarray,
                 strict: bool, two_sided: bool) -> None:
        self.points, self.normals, self.weights = points, normals, weights
        self.strict, self.two_sided = strict, two_sided


class _Checker:
    def __init__(self, scene: Scene) -> None:
        self.scene = scene
        self.file = str(scene.path) if scene.path is not None else "scene"
        self.lines = scene.key_lines
        self.tris: dict[int, np.ndarray] = {}
        self.closed: dict[int, bool] = {}

    def fail(self, path: tuple, fallback: int, label: str, key: str | None, text: str,
             value: Any = _NO_VALUE) -> NoReturn:
        line = _find_line(self.lines, path + ((key,) if key else ()), fallback)
        where = f"{self.file}:{line}: {label}"
        if key is not None:
            where += f": key '{key}'"
            if value is not _NO_VALUE:
                where += f" = {_fmt(value)}"
        raise SceneError(f"{where}: {text}")

    def fail_object(self, i: int, key: str | None, text: str, value: Any = _NO_VALUE) -> NoReturn:
        obj = self.scene.objects[i]
        self.fail(("object", i), obj.line, _object_label(i, obj), key, text, value)

    def obj_line(self, i: int) -> int:
        return _find_line(self.lines, ("object", i), self.scene.objects[i].line)

    # ---------------------------------------------------------------------------------------
    def run(self) -> None:
        self.geometry()
        self.media()
        self.camera_inside()
        self.source_overlap()
        self.tables()

    def geometry(self) -> None:
        from . import geometry

        for i, obj in enumerate(self.scene.objects):
            if obj.shape == "rect":
                verts, _ = geometry.rect_triangles(obj.center, obj.size, obj.normal, obj.tangent)
                self.closed[i] = False
            elif obj.shape == "box":
                verts, _ = geometry.box_triangles(obj.center, obj.size, obj.rotate_z_rad)
                self.closed[i] = True
            elif obj.shape == "mesh":
                try:
                    verts, _ = geometry.load_mesh(obj.file, scale=obj.scale,
                                                  translate=obj.translate,
                                                  rotate_z_rad=obj.rotate_z_rad,
                                                  smooth=obj.smooth)
                except ScatterkitValueError as exc:
                    self.fail_object(i, "file", f"{exc}", str(obj.file))
                verts = np.asarray(verts, dtype=float).reshape(-1, 3, 3)
                self.closed[i] = bool(geometry.is_closed(verts))
            else:
                self.closed[i] = True
                continue
            self.tris[i] = np.asarray(verts, dtype=float).reshape(-1, 3, 3)

    def media(self) -> None:
        for i, obj in enumerate(self.scene.objects):
            mat = self.scene.materials.get(obj.material)
            if isinstance(mat, DielectricSpec) and mat.medium is not None and not self.closed[i]:
                why = ("a rect is open" if obj.shape == "rect"
                       else "this mesh is not closed (watertight)")
                self.fail_object(i, "material", f"material {json.dumps(obj.material)} is filled "
                                 f"with medium {json.dumps(mat.medium)}, which needs a closed "
                                 f"shape (box, sphere or a closed mesh); {why}", obj.material)

    def _inside(self, i: int, p: np.ndarray) -> bool:
        from . import geometry

        obj = self.scene.objects[i]
        if obj.shape == "sphere":
            return float(np.linalg.norm(p - np.asarray(obj.center))) < obj.radius
        if obj.shape == "box":
            local = _rot_z(-obj.rotate_z_rad) @ (p - np.asarray(obj.center))
            return bool(np.all(np.abs(local) < 0.5 * np.asarray(obj.size)))
        if obj.shape == "mesh" and self.closed[i]:
            return bool(geometry.point_inside(self.tris[i], p))
        return False

    def camera_inside(self) -> None:
        cam = self.scene.camera
        p = np.asarray(cam.position)
        for i, obj in enumerate(self.scene.objects):
            if self._inside(i, p):
                self.fail(("camera",), cam.line, "[camera]", "position",
                          f"the camera at {_m(cam.position)} is inside "
                          f"{_object_label(i, obj)} (line {self.obj_line(i)}); it must be "
                          "outside every closed object")
        for k, src in enumerate(self.scene.sources):
            if float(np.linalg.norm(p - np.asarray(src.position))) < src.radius_m:
                line = _find_line(self.lines, ("source", k), src.line)
                self.fail(("camera",), cam.line, "[camera]", "position",
                          f"the camera at {_m(cam.position)} is inside the sphere of source "
                          f"{json.dumps(src.name)} ([[source]] #{k + 1}, line {line})")

    def source_overlap(self) -> None:
        import trimesh

        for k, src in enumerate(self.scene.sources):
            c = np.asarray(src.position)
            r = src.radius_m
            label = f"[[source]] #{k + 1} ({json.dumps(src.name)})"
            for i, obj in enumerate(self.scene.objects):
                if obj.shape == "sphere":
                    d = float(np.linalg.norm(c - np.asarray(obj.center)))
                    hit = abs(r - obj.radius) < d < r + obj.radius
                else:
                    tris = self.tris[i]
                    lo = tris.min(axis=1) - r
                    hi = tris.max(axis=1) + r
                    near = np.all((c >= lo) & (c <= hi), axis=1)
                    hit = False
                    if np.any(near):
                        sel = tris[near]
                        cp = trimesh.triangles.closest_point(sel, np.tile(c, (len(sel), 1)))
                        hit = bool(np.min(np.linalg.norm(cp - c, axis=1)) < r)
                if hit:
                    self.fail(("source", k), src.line, label, "position",
                              f"the source sphere at {_m(src.position)}, radius {r:.4g} m, "
                              f"cuts the surface of {_object_label(i, obj)} (line "
                              f"{self.obj_line(i)}); move it clear of the surface")
            for j in range(k):
                other = self.scene.sources[j]
                if float(np.linalg.norm(c - np.asarray(other.position))) < r + other.radius_m:
                    self.fail(("source", k), src.line, label, "position",
                              f"the source sphere at {_m(src.position)} overlaps source "
                              f"{json.dumps(other.name)}")

    # -- tables ------------------------------------------------------------------------------
    def samples(self, i: int) -> _Samples:
        obj = self.scene.objects[i]
        if obj.shape == "sphere":
            d = _fibonacci_sphere(600)
            pts = np.asarray(obj.center) + obj.radius * d
            return _Samples(pts, d, np.ones(len(d)), strict=False, two_sided=False)
        tris = self.tris[i]
        if obj.shape == "mesh" and len(tris) > 4000:
            tris = tris[np.linspace(0, len(tris) - 1, 4000).astype(int)]
        e1, e2 = tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]
        cr = np.cross(e1, e2)
        area = 0.5 * np.linalg.norm(cr, axis=1)
        ok = area > 0
        tris, cr, area = tris[ok], cr[ok], area[ok]
        nrm = cr / np.linalg.norm(cr, axis=1, keepdims=True)
        if obj.shape == "rect":
            nrm = np.broadcast_to(np.asarray(obj.normal), nrm.shape)
        elif obj.shape == "box":
            cen = tris.mean(axis=1) - np.asarray(obj.center)
            nrm = nrm * np.where(np.sum(nrm * cen, axis=1) < 0, -1.0, 1.0)[:, None]
        b = _bary(4 if obj.shape != "mesh" else 1)
        pts = np.einsum("kj,tjc->tkc", b, tris).reshape(-1, 3)
        nn = np.repeat(nrm, len(b), axis=0)
        w = np.repeat(area / len(b), len(b))
        return _Samples(pts, nn, w, strict=obj.shape == "rect",
                        two_sided=obj.shape in ("rect", "mesh"))

    def tables(self) -> None:
        infos: dict[Path, Any] = {}
        for name, mat in self.scene.materials.items():
            if isinstance(mat, DiffractiveSpec):
                for tp in mat.tables:
                    infos[tp] = self._table_info(name, mat, tp)
                self._table_set(name, mat, [infos[tp] for tp in mat.tables])
                if mat.mode == "geometric":
                    self._geometric(name, mat, [infos[tp] for tp in mat.tables])
        for i, obj in enumerate(self.scene.objects):
            mat = self.scene.materials.get(obj.material)
            if isinstance(mat, DiffractiveSpec) and mat.mode == "wave":
                self.coverage(i, mat, [infos[p] for p in mat.tables])

    def fail_material(self, name: str, key: str, text: str, value: Any = _NO_VALUE) -> NoReturn:
        mat = self.scene.materials[name]
        self.fail(("material", name), mat.line, f"[material.{_quote_name(name)}]", key, text,
                  value)

    def _table_info(self, name: str, mat: DiffractiveSpec, tp: Path) -> Any:
        from .diffractive import TableError, load_table_info

        try:
            info = load_table_info(tp)
        except (TableError, ScatterkitValueError, OSError) as exc:
            self.fail_material(name, "tables", f"{tp.name} is not a readable scatterkit table: "
                               f"{exc}")
        if mat.mode == "wave":
            wl = self.scene.settings.wavelengths.wavelengths_m
            lo, hi = float(np.min(info.wavelengths_m)), float(np.max(info.wavelengths_m))
            if wl[0] < lo * (1 - 1e-9) or wl[-1] > hi * (1 + 1e-9):
                self.fail_material(
                    name, "tables",
                    f"{tp.name} has wavelengths {lo * 1e9:.4g}-{hi * 1e9:.4g} nm, but the "
                    f"scene's bins ([render] wavelengths) are centred on {wl[0] * 1e9:.4g}-"
                    f"{wl[-1] * 1e9:.4g} nm; compute the table over the scene's range or "
                    "narrow the wavelengths")
        return info

    def _table_set(self, name: str, mat: DiffractiveSpec, infos: list[Any]) -> None:
        """The tables of one material share their grids and differ in azimuth."""
        if not infos:
            return
        first = infos[0]
        for info, tp in zip(infos[1:], mat.tables[1:], strict=True):
            same = (int(info.resolution) == int(first.resolution)
                    and np.shape(info.theta_i_rad) == np.shape(first.theta_i_rad)
                    and np.allclose(info.theta_i_rad, first.theta_i_rad, rtol=0, atol=1e-9)
                    and np.shape(info.source_ratio) == np.shape(first.source_ratio)
                    and np.allclose(info.source_ratio, first.source_ratio, rtol=1e-9, atol=0))
            if not same:
                self.fail_material(name, "tables", f"{tp.name} and {mat.tables[0].name} differ "
                                   "in their theta_i, source_ratio or resolution grids; the "
                                   "tables of one material must share them")
        phis = []
        for info, tp in zip(infos, mat.tables, strict=True):
            phi = float(info.phi_i_rad)
            if mat.symmetry == "mirror" and not -1e-9 <= phi <= math.pi / 2 + 1e-9:
                self.fail_material(name, "tables", f'symmetry = "mirror" needs tables with '
                                   f"phi_i in [0, 90] deg; {tp.name} has "
                                   f"{math.degrees(phi):.4g} deg")
            phis.append(round(phi % (2 * math.pi) if mat.symmetry == "none" else phi, 9))
        if len(set(phis)) != len(phis):
            self.fail_material(name, "tables", "two tables have the same incidence azimuth "
                               "phi_i; each table must be at its own azimuth")

    def _geometric(self, name: str, mat: DiffractiveSpec, infos: list[Any]) -> None:
        from scatterkit.data_formats import read

        surface: Any = mat.surface
        if surface is None:
            recorded = str(infos[0].surface_file or "") if infos else ""
            if not recorded or not Path(recorded).is_file():
                self.fail_material(name, "surface", "is missing: expected a height-map file "
                                   f"(the table {mat.tables[0].name} names "
                                   f"{json.dumps(recorded) if recorded else 'none'} that "
                                   "exists)")
            surface = Path(recorded)
        kw = {}
        if mat.surface_z_unit is not None:
            kw["z_unit"] = mat.surface_z_unit
        if mat.surface_pitch is not None:
            kw["pitch"] = mat.surface_pitch
        try:
            read(surface, **kw)
        except Exception as exc:  # any reader failure is a defect of the input
            self.fail_material(name, "surface", f"cannot read the height map: {exc}",
                               str(surface))
        if mat.conductor is None and infos:
            from ..materials import Material

            try:
                Material.resolve(infos[0].material).index(
                    self.scene.settings.wavelengths.wavelengths_m)
            except (ScatterkitValueError, OSError) as exc:
                self.fail_material(name, "tables", f"the facets take the material of "
                                   f"{mat.tables[0].name}, {json.dumps(infos[0].material)}: "
                                   f"{exc}; give 'conductor'")

    def coverage(self, i: int, mat: DiffractiveSpec, infos: list[Any]) -> None:
        obj = self.scene.objects[i]
        smp = self.samples(i)
        path, label = ("material", mat.name), f"[material.{_quote_name(mat.name)}]"
        where = f"{_object_label(i, obj)} (line {self.obj_line(i)})"
        tan = np.asarray(obj.tangent)
        for src in self.scene.sources:
            s_vec = np.asarray(src.position) - smp.points
            dist = np.linalg.norm(s_vec, axis=1)
            ok = dist > src.radius_m
            l_dir = s_vec / np.maximum(dist, 1e-300)[:, None]
            cos = np.sum(l_dir * smp.normals, axis=1)
            n_eff = smp.normals
            if smp.two_sided:
                n_eff = smp.normals * np.where(cos < 0, -1.0, 1.0)[:, None]
                cos = np.abs(cos)
            elif self._inside(i, np.asarray(src.position)):
                n_eff, cos = -smp.normals, -cos
            lit = ok & (cos > 1e-9)
            if not np.any(lit):
                continue
            theta = np.arccos(np.clip(cos[lit], -1.0, 1.0))
            ratio = src.radius_m / dist[lit]
            power = smp.weights[lit] * cos[lit] / dist[lit] ** 2
            src_txt = f"source {json.dumps(src.name)}"
            # incidence angle (the tables of one material share their grid in practice; each
            # table is checked)
            for tp, info in zip(mat.tables, infos, strict=True):
                th = np.sort(np.asarray(info.theta_i_rad, dtype=float))
                h_lo = 0.5 * (th[1] - th[0]) if th.size > 1 else math.radians(1.0)
                h_hi = 0.5 * (th[-1] - th[-2]) if th.size > 1 else math.radians(1.0)
                bad = (theta > th[-1] + h_hi + 1e-9) | (theta < th[0] - h_lo - 1e-9)
                if self._uncovered(bad, power, smp.strict):
                    worst = float(np.max(theta[bad]) if np.any(theta[bad] > th[-1])
                                  else np.min(theta[bad]))
                    frac = float(power[bad].sum() / power.sum())
                    extra = "" if smp.strict else f" ({100 * frac:.3g} % of its irradiance)"
                    self.fail(path, mat.line, label, "tables",
                              f"{tp.name} covers theta_i {math.degrees(th[0]):.4g}-"
                              f"{math.degrees(th[-1]):.4g} deg, but {src_txt} lights {where} "
                              f"at theta_i up to {math.degrees(worst):.4g} deg{extra}; extend "
                              "the table's incidence angles or move the source")
                r_min = float(np.min(info.source_ratio))
                if float(np.min(ratio)) < r_min * (1 - 1e-6):
                    k = int(np.argmin(ratio))
                    self.fail(path, mat.line, label, "tables",
                              f"{tp.name} covers rho/s >= {r_min:.4g}, but {src_txt} (radius "
                              f"{src.radius_m:.4g} m) is {float(dist[lit][k]):.4g} m from "
                              f"{where}: rho/s = {float(ratio[k]):.4g}, more coherent than "
                              "tabulated; add smaller source ratios to the table, or make the "
                              "source larger or nearer")
            if mat.symmetry == "mirror":
                self._azimuth(mat, infos, tan, n_eff[lit], l_dir[lit], theta, power, smp.strict,
                              path, label, src_txt, where)

    @staticmethod
    def _uncovered(bad: np.ndarray, power: np.ndarray, strict: bool) -> bool:
        if not np.any(bad):
            return False
        if strict:
            return True
        total = float(power.sum())
        return total > 0 and float(power[bad].sum()) > MAX_UNCOVERED_FRACTION * total

    def _azimuth(self, mat: DiffractiveSpec, infos: list[Any], tan: np.ndarray,
                 n: np.ndarray, l_dir: np.ndarray, theta: np.ndarray, power: np.ndarray,
                 strict: bool, path: tuple, label: str, src_txt: str, where: str) -> None:
        # the frame of the integrator: x = tangent projected on the plane (fallback n x e_x or
        # n x e_y), y = n x x
        x = tan[None, :] - np.sum(tan[None, :] * n, axis=1, keepdims=True) * n
        small = np.linalg.norm(x, axis=1) < 1e-6
        if np.any(small):
            alt = np.where((np.abs(n[:, 0]) < 0.9)[:, None],
                           np.stack([np.zeros(len(n)), n[:, 2], -n[:, 1]], axis=1),
                           np.stack([-n[:, 2], np.zeros(len(n)), n[:, 0]], axis=1))
            x = np.where(small[:, None], alt, x)
        x = x / np.linalg.norm(x, axis=1, keepdims=True)
        y = np.cross(n, x)
        phi = np.mod(np.arctan2(np.sum(l_dir * y, axis=1), np.sum(l_dir * x, axis=1)),
                     2 * math.pi)
        phi = _fold_quadrant(phi)
        tphi = np.sort(_fold_quadrant(np.mod(np.array([float(x.phi_i_rad) for x in infos]),
                                             2 * math.pi)))
        if tphi.size > 1:
            h_lo, h_hi = 0.5 * (tphi[1] - tphi[0]), 0.5 * (tphi[-1] - tphi[-2])
        else:
            h_lo = h_hi = math.pi / 4
        defined = theta > math.radians(1.0)
        bad = defined & ((phi < tphi[0] - h_lo - 1e-9) | (phi > tphi[-1] + h_hi + 1e-9))
        if self._uncovered(bad, power, strict):
            worst = float(phi[bad][0])
            self.fail(path, mat.line, label, "tables",
                      f"the tables cover incidence azimuths phi_i "
                      f"{math.degrees(tphi[0]):.4g}-{math.degrees(tphi[-1]):.4g} deg (folded "
                      f"into 0-90 deg), but {src_txt} lights {where} at phi_i = "
                      f"{math.degrees(worst):.4g} deg; add tables at more azimuths")


def _fold_quadrant(phi: np.ndarray) -> np.ndarray:
    phi = np.where(phi > math.pi, 2 * math.pi - phi, phi)
    return np.where(phi > math.pi / 2, math.pi - phi, phi)


def check_scene(scene: Scene) -> None:
    """Check what needs more than one table of the scene, before rendering.

    Reads every mesh (:func:`scatterkit.render.geometry.load_mesh`) and every table
    (:func:`scatterkit.render.diffractive.load_table_info`) and height map, and refuses: a
    medium inside an open shape; a camera inside a sphere, box, closed mesh or source; a source
    sphere cutting an object's surface or another source; tables that do not cover the scene's
    wavelengths, incidence angles, source ratios :math:`\\rho/s` or (``symmetry = "mirror"``)
    azimuths. See the module docstring for the exact rules. Ratios above a table's largest are
    accepted: the renderer clamps them (the coherence is already lost there).

    Parameters
    ----------
    scene : Scene
        As returned by :func:`load_scene` (which calls this unless ``check=False``).

    Raises
    ------
    SceneError
        The first defect found, naming ``file:line`` and the key.
    """
    _Checker(scene).run()
