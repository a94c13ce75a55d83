"""Compute the lobe of a brushed aluminium patch under a lamp, and show it.

Writes, into the folder given as the first argument (default ``./lobe_example``):
``lobe.nc`` (the lobe Dataset), ``lobe3d.png`` (off-screen 3D view), ``lobe3d.html`` (the
same scene as a self-contained interactive page), and ``hemisphere.png`` (the hemispherical
map). With a display, ``--show`` also opens the interactive window (keys m, c, n, b).

Run: ``python examples/show_lobe.py [OUTDIR] [--show]``; needs ``scatterkit[viz]``.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import scatterkit
from scatterkit.source import NaturalSource
from scatterkit.synth import brushed_surface
from scatterkit.viz import lobe3d
from scatterkit.viz.lobe_figure import hemisphere_figure


def main(argv: list[str]) -> int:
    show = "--show" in argv
    args = [a for a in argv if a != "--show"]
    out = Path(args[0] if args else "lobe_example")
    out.mkdir(parents=True, exist_ok=True)

    # a brushed patch, 64 um square, lit by an 8 mm lamp 30 cm away at 30 degrees
    hm = brushed_surface((256, 256), 0.25e-6, 40e-9, 20e-6, 1.5e-6, seed=1)
    source = NaturalSource(8e-3, 0.30, theta_i_rad=math.radians(30.0), phi_i_rad=0.0)
    lobe = scatterkit.brdf(hm, source, material="aluminium", wavelengths="400nm:700nm:8",
                           resolution=128)
    lobe.to_netcdf(out / "lobe.nc", engine="h5netcdf")

    lobe3d.screenshot(lobe, out / "lobe3d.png", size=(1000, 700), scale="log")
    lobe3d.export_html(lobe, out / "lobe3d.html", scale="log")
    hemisphere_figure(lobe).savefig(out / "hemisphere.png", dpi=100)
    print(f"wrote {out}/lobe.nc, lobe3d.png, lobe3d.html, hemisphere.png")
    if show:
        lobe3d.show(lobe, scale="log")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
