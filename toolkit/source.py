"""The natural light source: solid angle, spatial coherence on the surface, angular kernel.

Implements the sourcing operator of Steinberg & Yan 2021, "A Generic Framework for Physical Light
Transport", ACM TOG 40(4), Def. 5.1 (a spherical source of independent, randomly polarised
radiators), the impulse response :math:`P` of Eq. 41 and its Fourier transform, normalised to
a unit-integral kernel :math:`W` (scatterkit physics reference, Secs. 2–3). Only the ratio
:math:`\\rho/s` of source radius to distance enters (besides the direction).

Two source models are registered in :data:`KERNELS` and chosen with ``method=``:

``"ball"`` (default)
    Optically thin uniform ball (the paper's model): :math:`\\mu(b) = 3 j_1(b)/b`, first zero
    :math:`x_0 = 4.4934` (root of :math:`\\tan x = x`), kernel a half-ellipsoid.
``"disk"``
    Uniform Lambertian disk: :math:`\\mu(b) = 2 J_1(b)/b`, first zero 3.8317, flat kernel.

Conventions
-----------
:math:`\\Omega'` points from the surface to the source centre, with polar angle
:math:`\\theta_i` and azimuth :math:`\\phi_i` (from +x). For a separation :math:`\\mathbf d`
in the plane :math:`z=0`, :math:`b = (k\\rho/s)|\\Omega'\\times\\mathbf d|
= a\\sqrt{\\cos^2\\theta_i d_\\parallel^2 + d_\\perp^2}` with :math:`d_\\parallel` along the
plane of incidence. Angular frequencies :math:`\\mathbf q` in rad/m, lengths in metres.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from .errors import ScatterkitValueError

__all__ = [
    "BALL_FIRST_ZERO",
    "DISK_FIRST_ZERO",
    "KERNELS",
    "KERNEL_METHODS",
    "NaturalSource",
    "SourceKernel",
    "angular_kernel",
    "coherence_function",
    "coherence_radius",
    "degree_of_coherence",
    "impulse_response",
    "impulse_response_transform",
    "kernel_radius",
    "solid_angle",
]

#: First positive root of :math:`\tan x = x` (first zero of :math:`J_{3/2}`).
BALL_FIRST_ZERO = 4.493409457909064
#: First positive zero of :math:`J_1` (Airy disk).
DISK_FIRST_ZERO = 3.8317059702075125

_SERIES_LIMIT = 0.1


# -- dimensionless coherence functions -------------------------------------------------------
def _mu_ball(b: np.ndarray) -> np.ndarray:
    """:math:`3 j_1(b)/b = 3(\\sin b - b\\cos b)/b^3` with a Taylor series below b = 0.1."""
    b = np.abs(np.asarray(b, dtype=np.float64))
    small = b < _SERIES_LIMIT
    with np.errstate(divide="ignore", invalid="ignore"):
        closed = 3.0 * (np.sin(b) - b * np.cos(b)) / b**3
    x2 = b * b
    # sum_n 3 (-1)^n b^{2n} / (2^n n! (2n+3)!!), terms to b^10 (relative error < 1e-18 at 0.1)
    series = 1.0 + x2 * (
        -1.0 / 10 + x2 * (1.0 / 280 + x2 * (-1.0 / 15120 + x2 * (1.0 / 1330560
        + x2 * (-1.0 / 172972800))))
    )
    return np.where(small, series, closed)


def _mu_disk(b: np.ndarray) -> np.ndarray:
    """:math:`2 J_1(b)/b` with a Taylor series below b = 0.1."""
    from scipy import special  # lazy: keeps `import scatterkit.source` light

    b = np.abs(np.asarray(b, dtype=np.float64))
    small = b < _SERIES_LIMIT
    with np.errstate(divide="ignore", invalid="ignore"):
        closed = 2.0 * special.j1(b) / b
    x2 = 0.25 * b * b
    # sum_n (-1)^n (b/2)^{2n} / (n! (n+1)!)
    series = 1.0 + x2 * (-1.0 / 2 + x2 * (1.0 / 12 + x2 * (-1.0 / 144 + x2 * (1.0 / 2880))))
    return np.where(small, series, closed)


def _w_ball(t2: np.ndarray) -> np.ndarray:
    """Unit-disk profile of the ball kernel, integral 1 over the unit disk: (3/2pi) sqrt(1-t^2)."""
    return np.where(t2 < 1.0, 1.5 / np.pi * np.sqrt(np.clip(1.0 - t2, 0.0, None)), 0.0)


def _w_disk(t2: np.ndarray) -> np.ndarray:
    """Unit-disk profile of the disk kernel: 1/pi inside."""
    return np.where(t2 < 1.0, 1.0 / np.pi, 0.0)


@dataclass(frozen=True)
class SourceKernel:
    """One source model: its coherence function and its angular brightness profile.

    Parameters
    ----------
    name : str
        Registry key.
    coherence : callable
        :math:`\\mu(b)`, dimensionless, of the dimensionless argument :math:`b \\ge 0`.
    profile : callable
        Kernel on the unit disk as a function of :math:`t^2` (normalised radius squared),
        with unit integral over the plane; zero for :math:`t \\ge 1`.
    first_zero : float
        First zero :math:`x_0` of :math:`\\mu`.
    description : str
        One-line description.
    """

    name: str
    coherence: Callable[[np.ndarray], np.ndarray]
    profile: Callable[[np.ndarray], np.ndarray]
    first_zero: float
    description: str


#: Registry of source models (colour-science's ``*_METHODS`` pattern).
KERNELS: dict[str, SourceKernel] = {
    "ball": SourceKernel(
        "ball", _mu_ball, _w_ball, BALL_FIRST_ZERO,
        "optically thin uniform ball: mu = 3 j1(b)/b",
    ),
    "disk": SourceKernel(
        "disk", _mu_disk, _w_disk, DISK_FIRST_ZERO,
        "uniform Lambertian disk: mu = 2 J1(b)/b (Airy)",
    ),
}
KERNEL_METHODS = tuple(KERNELS)


def _kernel(method: str) -> SourceKernel:
    try:
        return KERNELS[str(method).lower()]
    except KeyError:
        raise ScatterkitValueError(
            f"unknown source kernel {method!r}; expected one of {', '.join(KERNELS)}"
        ) from None


# -- validation helpers ---------------------------------------------------------------------
def _ratio(radius_m: Any, distance_m: Any) -> np.ndarray:
    rho = np.asarray(radius_m, dtype=np.float64)
    s = np.asarray(distance_m, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        bad = (rho <= 0) | (s <= rho) | np.isinf(rho) | np.isinf(s)
    if np.any(bad):
        raise ScatterkitValueError(
            "the source needs 0 < radius_m < distance_m (finite); got radius "
            f"{float(np.broadcast_to(rho, bad.shape)[bad].flat[0])!r} m, distance "
            f"{float(np.broadcast_to(s, bad.shape)[bad].flat[0])!r} m"
        )
    return rho / s


def _check_positive(name: str, value: Any) -> np.ndarray:
    v = np.asarray(value, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        bad = (v <= 0) | np.isinf(v)
    if np.any(bad):
        raise ScatterkitValueError(
            f"{name} must be positive and finite, got {float(v[bad].flat[0])!r}"
        )
    return v


def _check_theta(theta_i_rad: Any) -> np.ndarray:
    t = np.asarray(theta_i_rad, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        bad = (t < 0) | (t >= np.pi / 2)
    if np.any(bad):
        raise ScatterkitValueError(
            f"theta_i_rad must lie in [0, pi/2) rad, got {float(t[bad].flat[0])!r}"
        )
    return t


# -- public functions ------------------------------------------------------------------------
def solid_angle(radius_m: float | np.ndarray, distance_m: float | np.ndarray) -> np.ndarray:
    """Solid angle subtended by a sphere, :math:`\\Theta = 2\\pi(1-\\sqrt{1-(\\rho/s)^2})`.

    Parameters
    ----------
    radius_m, distance_m : array_like of float
        Source radius :math:`\\rho` and centre distance :math:`s` in metres (broadcast together);
        NaN propagates.

    Returns
    -------
    ndarray of float
        Solid angle in sr.

    Raises
    ------
    ScatterkitValueError
        Unless :math:`0 < \\rho < s`.

    Notes
    -----
    Evaluated as :math:`2\\pi u^2/(1+\\sqrt{1-u^2})`, :math:`u=\\rho/s`, which has no
    cancellation for small sources.

    Examples
    --------
    >>> float(solid_angle(6.96e8, 1.495979e11))  # the Sun
    6.800...e-05
    """
    u = _ratio(radius_m, distance_m)
    return 2.0 * np.pi * u * u / (1.0 + np.sqrt(1.0 - u * u))


def kernel_radius(
    wavelength_m: float | np.ndarray, radius_m: float | np.ndarray, distance_m: float | np.ndarray
) -> np.ndarray:
    """Kernel radius :math:`a = k\\rho/s = 2\\pi\\rho/(\\lambda s)` in rad/m (broadcast)."""
    lam = _check_positive("wavelength_m", wavelength_m)
    return 2.0 * np.pi / lam * _ratio(radius_m, distance_m)


def coherence_function(b: float | np.ndarray, *, method: str = "ball") -> np.ndarray:
    """Degree of coherence :math:`\\mu(b)` as a function of the dimensionless :math:`b`.

    Parameters
    ----------
    b : array_like of float
        :math:`b = (k\\rho/s)|\\Omega'\\times\\mathbf d|` (dimensionless, >= 0; the sign is
        ignored); NaN gives NaN.
    method : {"ball", "disk"}
        Source model (:data:`KERNELS`).

    Returns
    -------
    ndarray of float
        ``3 j1(b)/b`` (ball) or ``2 J1(b)/b`` (disk); 1 at ``b = 0``.

    Notes
    -----
    Below :math:`b = 0.1` a Taylor series replaces the closed form, whose two terms cancel to
    :math:`b^3/3` and would lose about :math:`\\log_{10}(3/b^2)` digits.
    """
    return _kernel(method).coherence(b)


def degree_of_coherence(
    dx_m: float | np.ndarray,
    dy_m: float | np.ndarray,
    wavelength_m: float | np.ndarray,
    radius_m: float | np.ndarray,
    distance_m: float | np.ndarray,
    theta_i_rad: float | np.ndarray = 0.0,
    phi_i_rad: float | np.ndarray = 0.0,
    *,
    method: str = "ball",
) -> np.ndarray:
    """Degree of coherence :math:`\\mu(\\mathbf d)` between two surface points.

    Parameters
    ----------
    dx_m, dy_m : array_like of float
        Components of the separation :math:`\\mathbf d` in the mean plane, metres.
    wavelength_m : array_like of float
        Vacuum wavelength in metres.
    radius_m, distance_m : array_like of float
        Source radius and centre distance in metres (only their ratio matters).
    theta_i_rad, phi_i_rad : array_like of float
        Polar angle in [0, pi/2) and azimuth (from +x) of the direction towards the source, rad.
    method : {"ball", "disk"}
        Source model.

    Returns
    -------
    ndarray of float
        :math:`\\mu`, dimensionless, broadcast shape of all inputs.

    Notes
    -----
    .. math:: \\mu = \\mu_0(b),\\quad b = \\frac{k\\rho}{s}\\sqrt{|\\mathbf d|^2
       - \\sin^2\\theta_i(\\mathbf d\\cdot\\hat c)^2},\\quad \\hat c = (\\cos\\phi_i,\\sin\\phi_i)

    i.e. :math:`b = (k\\rho/s)|\\Omega'\\times\\mathbf d|` (physics reference Sec. 2).

    Examples
    --------
    >>> float(degree_of_coherence(1.0, 0.0, 2 * np.pi / 9.0, 0.3, 1.0))  # a = 2.7 rad/m, d = 1 m
    0.43718559117...
    """
    theta = _check_theta(theta_i_rad)
    a = kernel_radius(wavelength_m, radius_m, distance_m)
    dx = np.asarray(dx_m, dtype=np.float64)
    dy = np.asarray(dy_m, dtype=np.float64)
    phi = np.asarray(phi_i_rad, dtype=np.float64)
    along = dx * np.cos(phi) + dy * np.sin(phi)
    cross2 = dx * dx + dy * dy - np.sin(theta) ** 2 * along * along
    b = a * np.sqrt(np.clip(cross2, 0.0, None))
    return _kernel(method).coherence(b)


def coherence_radius(
    wavelength_m: float | np.ndarray,
    radius_m: float | np.ndarray,
    distance_m: float | np.ndarray,
    *,
    method: str = "ball",
) -> np.ndarray:
    """Coherence radius :math:`d_c = x_0 s/(k\\rho) = (x_0/2\\pi)\\,\\lambda s/\\rho`.

    The separation (transverse to the line of sight) at which :math:`\\mu` first vanishes.

    Parameters
    ----------
    wavelength_m, radius_m, distance_m : array_like of float
        Vacuum wavelength, source radius and centre distance, metres (broadcast).
    method : {"ball", "disk"}
        ``x0 = 4.4934`` (ball) or ``3.8317`` (disk).

    Returns
    -------
    ndarray of float
        :math:`d_c` in metres. On the surface at oblique incidence it is stretched by
        :math:`1/\\cos\\theta_i` along the plane of incidence.

    Examples
    --------
    >>> round(float(coherence_radius(0.5e-6, 6.96e8, 1.495979e11)) * 1e6, 2)  # Sun, um
    76.86
    """
    return _kernel(method).first_zero / kernel_radius(wavelength_m, radius_m, distance_m)


def angular_kernel(
    qx_rad_m: float | np.ndarray,
    qy_rad_m: float | np.ndarray,
    wavelength_m: float | np.ndarray,
    radius_m: float | np.ndarray,
    distance_m: float | np.ndarray,
    theta_i_rad: float | np.ndarray = 0.0,
    phi_i_rad: float | np.ndarray = 0.0,
    *,
    method: str = "ball",
) -> np.ndarray:
    """Unit-integral angular kernel :math:`W(\\mathbf q)`, the Fourier transform of :math:`\\mu`.

    Parameters
    ----------
    qx_rad_m, qy_rad_m : array_like of float
        Tangential angular frequency offset :math:`\\mathbf q` in rad/m.
    wavelength_m, radius_m, distance_m : array_like of float
        Vacuum wavelength, source radius and centre distance, metres.
    theta_i_rad, phi_i_rad : array_like of float
        Direction towards the source (rad); ``theta_i_rad`` in [0, pi/2).
    method : {"ball", "disk"}
        Source model.

    Returns
    -------
    ndarray of float
        :math:`W` in m² (so that :math:`\\int W\\,d^2q = 1`), broadcast shape.

    Notes
    -----
    With :math:`a = k\\rho/s`, :math:`\\hat u` the in-plane direction (away from the source)
    and :math:`t^2 = (\\mathbf q\\cdot\\hat u)^2/(a\\cos\\theta_i)^2
    + (\\mathbf q\\cdot\\hat v)^2/a^2`:

    .. math:: W_{\\rm ball} = \\frac{3}{2\\pi a^2\\cos\\theta_i}\\sqrt{1-t^2},\\qquad
              W_{\\rm disk} = \\frac{1}{\\pi a^2\\cos\\theta_i}\\qquad (t<1),

    zero outside; :math:`\\mu(\\mathbf d)=\\int W e^{i\\mathbf q\\cdot\\mathbf d}d^2q`
    (physics reference Sec. 3, the normalised Eq. 41).
    """
    theta = _check_theta(theta_i_rad)
    a = kernel_radius(wavelength_m, radius_m, distance_m)
    qx = np.asarray(qx_rad_m, dtype=np.float64)
    qy = np.asarray(qy_rad_m, dtype=np.float64)
    phi = np.asarray(phi_i_rad, dtype=np.float64)
    c = np.cos(theta)
    q_along = qx * np.cos(phi) + qy * np.sin(phi)
    q_across = -qx * np.sin(phi) + qy * np.cos(phi)
    t2 = (q_along / (a * c)) ** 2 + (q_across / a) ** 2
    out = _kernel(method).profile(t2) / (a * a * c)
    return np.where(np.isnan(t2), np.nan, out)


def impulse_response(
    d_m: float | np.ndarray, a_rad_m: float | np.ndarray, distance_m: float | np.ndarray
) -> np.ndarray:
    """Impulse response of Eq. 41 at normal incidence, :math:`P(d) = s^{3/2}J_{3/2}(ad)/d^{3/2}`.

    Parameters
    ----------
    d_m : array_like of float
        Separation :math:`|\\mathbf d|` in metres (>= 0).
    a_rad_m : array_like of float
        Kernel radius :math:`a = k\\rho/s` in rad/m.
    distance_m : array_like of float
        Source distance :math:`s` in metres.

    Returns
    -------
    ndarray of float
        :math:`P` (m^{3/2} times (rad/m)^{3/2}); :math:`P(0)=\\tfrac13\\sqrt{2/\\pi}
        s^{3/2}a^{3/2}`; :math:`P/P(0) = \\mu_{\\rm ball}(ad)`.
    """
    a = _check_positive("a_rad_m", a_rad_m)
    s = _check_positive("distance_m", distance_m)
    p0 = np.sqrt(2.0 / np.pi) / 3.0 * s**1.5 * a**1.5
    return p0 * _mu_ball(a * np.asarray(d_m, dtype=np.float64))


def impulse_response_transform(
    q_rad_m: float | np.ndarray, a_rad_m: float | np.ndarray, distance_m: float | np.ndarray
) -> np.ndarray:
    """Closed-form 2-D Fourier transform of :func:`impulse_response` (normal incidence).

    Returns
    -------
    ndarray of float
        :math:`\\mathcal F\\{P\\}(q) = 2\\sqrt{2\\pi}\\,s^{3/2}a^{-3/2}\\sqrt{a^2-q^2}` for
        :math:`q<a`, 0 otherwise (Weber–Schafheitlin integral; physics reference Sec. 3).

    Examples
    --------
    >>> round(float(impulse_response_transform(0.0, 2.7, 0.3)), 13)
    0.5013256549262
    """
    a = _check_positive("a_rad_m", a_rad_m)
    s = _check_positive("distance_m", distance_m)
    q = np.abs(np.asarray(q_rad_m, dtype=np.float64))
    root = np.sqrt(np.clip(a * a - q * q, 0.0, None))
    inside = 2.0 * np.sqrt(2.0 * np.pi) * s**1.5 * a**-1.5 * root
    return np.where(np.isnan(q), np.nan, np.where(q < a, inside, 0.0))


# -- the domain object -----------------------------------------------------------------------
@dataclass(frozen=True)
class NaturalSource:
    """A spherical natural (incoherent, unpolarised) source far from the surface.

    Parameters
    ----------
    radius_m : float
        Source radius :math:`\\rho` in metres (> 0).
    distance_m : float
        Distance :math:`s` from the surface patch to the source centre, metres (> radius).
    theta_i_rad : float
        Polar angle of the direction to the source centre, in [0, pi/2) rad.
    phi_i_rad : float
        Azimuth of that direction, measured from +x, rad.
    spectrum : object, optional
        Spectral radiance specification (anything :func:`scatterkit.spectra.resolve_spectrum`
        accepts); ``None`` means D65. Not resolved here (keeps colour-science unimported).
    kernel : {"ball", "disk"}
        Source model (:data:`KERNELS`).

    Examples
    --------
    >>> sun = NaturalSource(6.96e8, 1.495979e11)
    >>> round(float(sun.coherence_radius(0.5e-6)) * 1e6, 2)
    76.86
    """

    radius_m: float
    distance_m: float
    theta_i_rad: float = 0.0
    phi_i_rad: float = 0.0
    spectrum: Any = None
    kernel: str = "ball"

    def __post_init__(self) -> None:
        for name in ("radius_m", "distance_m", "theta_i_rad", "phi_i_rad"):
            value = getattr(self, name)
            try:
                value = float(value)
            except (TypeError, ValueError):
                raise ScatterkitValueError(f"{name} must be a number, got {value!r}") from None
            if not math.isfinite(value):
                raise ScatterkitValueError(f"{name} must be finite, got {value!r}")
            object.__setattr__(self, name, value)
        _ratio(self.radius_m, self.distance_m)
        _check_theta(self.theta_i_rad)
        object.__setattr__(self, "kernel", _kernel(self.kernel).name)

    @property
    def ratio(self) -> float:
        """:math:`u = \\rho/s` (dimensionless); the only size parameter that matters."""
        return self.radius_m / self.distance_m

    @property
    def angular_radius_rad(self) -> float:
        """:math:`\\alpha = \\arcsin(\\rho/s)` in rad."""
        return math.asin(self.ratio)

    @property
    def solid_angle_sr(self) -> float:
        """Solid angle :math:`\\Theta` in sr."""
        return float(solid_angle(self.radius_m, self.distance_m))

    @property
    def direction(self) -> np.ndarray:
        """Unit vector :math:`\\Omega'` from the surface to the source centre, shape (3,)."""
        st = math.sin(self.theta_i_rad)
        ct = math.cos(self.theta_i_rad)
        return np.array([st * math.cos(self.phi_i_rad), st * math.sin(self.phi_i_rad), ct])

    def coherence_radius(self, wavelength_m: float | np.ndarray) -> np.ndarray:
        """Coherence radius in metres at the given wavelengths (see :func:`coherence_radius`)."""
        return coherence_radius(wavelength_m, self.radius_m, self.distance_m, method=self.kernel)

    def degree_of_coherence(
        self, dx_m: float | np.ndarray, dy_m: float | np.ndarray, wavelength_m: float | np.ndarray
    ) -> np.ndarray:
        """:math:`\\mu(\\mathbf d)` on the surface (see :func:`degree_of_coherence`)."""
        return degree_of_coherence(
            dx_m, dy_m, wavelength_m, self.radius_m, self.distance_m,
            self.theta_i_rad, self.phi_i_rad, method=self.kernel,
        )

    def angular_kernel(
        self, qx_rad_m: float | np.ndarray, qy_rad_m: float | np.ndarray,
        wavelength_m: float | np.ndarray,
    ) -> np.ndarray:
        """:math:`W(\\mathbf q)` in m² (see :func:`angular_kernel`)."""
        return angular_kernel(
            qx_rad_m, qy_rad_m, wavelength_m, self.radius_m, self.distance_m,
            self.theta_i_rad, self.phi_i_rad, method=self.kernel,
        )
