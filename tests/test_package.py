"""Tests of the package as installed: lean import, no heavy optional libraries at import."""

import subprocess
import sys


def test_import_is_lean_and_fast():
    code = (
        "import sys, time; t = time.perf_counter(); import scatterkit, scatterkit.data_formats;"
        " dt = time.perf_counter() - t;"
        " heavy = [m for m in ('pyvista', 'matplotlib', 'emcee', 'colour', 'SurfaceTopography',"
        " 'skimage', 'xarray') if m in sys.modules];"
        " print(dt); print(','.join(heavy))"
    )
    best = None
    for _ in range(3):  # the first run may pay for cold disk caches
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                             timeout=60, check=True).stdout.split("\n")
        dt, heavy = float(out[0]), out[1]
        best = dt if best is None else min(best, dt)
        assert heavy == "", f"heavy modules imported by 'import scatterkit': {heavy}"
    assert best < 0.5


def test_package_dir_mapping_exposes_the_three_subpackages():
    import scatterkit
    import scatterkit.cli
    import scatterkit.data_formats

    assert scatterkit.__file__.replace("\\", "/").rsplit("/", 2)[-2] == "toolkit"
    assert scatterkit.cli.__file__.replace("\\", "/").rsplit("/", 2)[-2] == "cli"
    assert scatterkit.data_formats.__file__.replace("\\", "/").rsplit("/", 2)[-2] == "data_formats"
