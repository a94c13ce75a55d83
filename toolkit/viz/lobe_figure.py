"""Matplotlib figures of BRDF lobes (the hemispherical maps of Steinberg & Yan 2021, Figs. 4-6).

Every function takes a lobe Dataset from :func:`scatterkit.brdf` and returns the Figure, so a
user can restyle it. Matplotlib is imported here only, with the Agg backend when no display is
available.
"""

from __future__ import annotations

import math
import os
from typing import Any

import numpy as np

__all__ = ["hemisphere_figure", "in_plane_cut"]


def _pyplot() -> Any:
    import matplotlib

    if not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _caption(ds: Any) -> str:
    a = ds.attrs
    return (f"theta_i {math.degrees(a['theta_i_rad']):.3g} deg, source rho "
            f"{a['source_radius_m'] * 1e3:.3g} mm at s {a['source_distance_m'] * 1e2:.3g} cm "
            f"(d_c {a['coherence_radius_550nm_m'] * 1e6:.3g} um at 550 nm), "
            f"{a.get('material', '')}, model {a.get('model', '')}")


def hemisphere_figure(ds: Any, *, log: bool = True, dynamic_range: float = 1e4) -> Any:
    """Hemispherical map of a lobe: luminance-weighted BRDF and sRGB colour.

    Parameters
    ----------
    ds : xarray.Dataset
        A gridded lobe (dims ``v``, ``u``) from :func:`scatterkit.brdf`.
    log : bool
        Logarithmic luminance scale (default), normalised to the peak.
    dynamic_range : float
        Decades shown on the log scale: values below peak / dynamic_range are clipped.

    Returns
    -------
    matplotlib.figure.Figure
    """
    plt = _pyplot()
    if "u" not in ds.dims:
        raise ValueError("hemisphere_figure needs a gridded lobe (dims v, u)")
    u, v = ds.u.values, ds.v.values
    lum = ds.brdf_luminance.values
    peak = np.nanmax(lum) if np.isfinite(lum).any() else 1.0
    norm = lum / peak
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.8), constrained_layout=True)
    extent = (u[0], u[-1], v[0], v[-1])
    if log:
        img = np.log10(np.clip(norm, 1.0 / dynamic_range, None))
        im = axes[0].imshow(img, origin="lower", extent=extent, cmap="magma",
                            vmin=-math.log10(dynamic_range), vmax=0)
        fig.colorbar(im, ax=axes[0], label="log10 normalised luminance BRDF")
    else:
        im = axes[0].imshow(norm, origin="lower", extent=extent, cmap="magma", vmin=0, vmax=1)
        fig.colorbar(im, ax=axes[0], label="normalised luminance BRDF")
    rgb = np.nan_to_num(ds.sRGB.values, nan=0.0)
    axes[1].imshow(np.clip(rgb, 0, 1), origin="lower", extent=extent)
    for ax, title in zip(axes, ("luminance", "sRGB (peak Y = 1)"), strict=True):
        t = np.linspace(0, 2 * np.pi, 361)
        ax.plot(np.cos(t), np.sin(t), color="0.6", lw=0.8)
        ax.set_xlabel("u = e_x")
        ax.set_ylabel("v = e_y")
        ax.set_title(title)
        ax.set_aspect("equal")
    fig.suptitle(_caption(ds), fontsize=9)
    return fig


def in_plane_cut(ds: Any, *, reference: Any = None) -> Any:
    """Log luminance BRDF along the map's x axis (v = 0), the plane of incidence for phi_i = 0.

    Parameters
    ----------
    ds : xarray.Dataset
        A gridded lobe.
    reference : (theta_deg, brdf) tuple, optional
        A reference curve to overlay (e.g. a measurement), degrees and 1/sr.

    Returns
    -------
    matplotlib.figure.Figure
    """
    plt = _pyplot()
    row = int(np.argmin(np.abs(ds.v.values)))
    u = ds.u.values
    lum = ds.brdf_luminance.values[row]
    theta = np.degrees(np.arcsin(np.clip(u, -1, 1)))
    fig, ax = plt.subplots(figsize=(6, 4), constrained_layout=True)
    ax.semilogy(theta, lum, label="scatterkit (luminance)")
    if reference is not None:
        ax.semilogy(reference[0], reference[1], "--", label="reference")
    ax.set_xlabel("signed outgoing angle along x (deg)")
    ax.set_ylabel("BRDF (1/sr)")
    ax.legend()
    ax.set_title(_caption(ds), fontsize=8)
    return fig
