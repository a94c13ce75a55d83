"""Shared test configuration: where the test data live, the fast/slow tiers, numba's compile.

* ``SHARED_DATA``: the corpus of real instrument files beside the repository
  (``../shared/data``; override with the environment variable ``SCATTERKIT_SHARED_DATA``).
  Tests that need it skip when it is absent (a fresh clone without the corpus). The paths are
  defined once, in ``tests/_corpus.py`` (``CORPUS``, ``SHIPPED``), and named here as well.
* ``REPO_DATA``: the small real-data set shipped inside the repository (``tests/data``).
* ``slow`` marks tests over about 4 CPU-s (10 s wall on two cores), and test modules whose shared
  fixtures cost that much; ``pytest -m "not slow"`` is the fast tier, the full suite
  is what CI runs.
* The numba kernels of the BRDF engine and of the path tracer are compiled (or loaded from
  numba's on-disk cache) once, before the first test of a module that uses them, by two session
  fixtures (``compiled_kernels``, ``compiled_render``): the compile time is reported as that
  fixture's setup, not added to whichever test happens to run first. The path tracer's cold
  compile takes about two minutes on two cores; numba caches it beside the sources, so only the
  first run of a fresh clone pays it.
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import pytest
from _corpus import CORPUS, HAVE_CORPUS, SHIPPED

#: The real-file corpus beside the repository (../shared/data).
SHARED_DATA: Path = CORPUS

#: The small real-data set inside the repository.
REPO_DATA: Path = SHIPPED

#: Skip marker for tests that need the shared corpus.
needs_shared_data = pytest.mark.skipif(
    not HAVE_CORPUS, reason=f"shared test data absent ({SHARED_DATA})"
)


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """The shared real-file corpus; skips the test when it is absent."""
    if not HAVE_CORPUS:
        pytest.skip(f"shared test data absent ({SHARED_DATA})")
    return SHARED_DATA


#: Test modules whose text names one of these compute BRDFs and get ``compiled_kernels``.
_ENGINE_WORDS = ("brdf(", "scatterkit.lobe", "from scatterkit import lobe", "tables", "fit(")
#: ... and these use the path tracer and get ``compiled_render``.
_RENDER_WORDS = ("scatterkit.render", '["render"')


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    seen: dict[Path, tuple[bool, bool]] = {}
    for item in items:
        path = Path(str(item.fspath))
        if path not in seen:
            try:
                text = path.read_text(encoding="utf-8")
            except OSError:
                text = ""
            seen[path] = (any(w in text for w in _ENGINE_WORDS),
                          any(w in text for w in _RENDER_WORDS))
        engine, renders = seen[path]
        if renders:
            item.fixturenames.insert(0, "compiled_render")  # type: ignore[attr-defined]
        if engine:
            item.fixturenames.insert(0, "compiled_kernels")  # type: ignore[attr-defined]


@pytest.fixture(scope="session")
def compiled_kernels() -> None:
    """Compile the BRDF engine's numba kernels once per test run (a 16 x 16 map, 8 x 8
    directions: every kernel of the fast route with the dtypes it uses). Nothing to do where
    ``SCATTERKIT_NO_NUMBA`` selects the numpy twins."""
    if os.environ.get("SCATTERKIT_NO_NUMBA"):
        return
    import numpy as np

    import scatterkit
    from scatterkit import HeightMap
    from scatterkit.source import NaturalSource

    rng = np.random.default_rng(0)
    hm = HeightMap(rng.normal(scale=2e-9, size=(16, 16)), 0.25e-6, 0.25e-6)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        scatterkit.brdf(hm, NaturalSource(8e-3, 0.3, theta_i_rad=0.3), wavelengths="550nm",
                        resolution=8)


@pytest.fixture(scope="session")
def compiled_render() -> None:
    """Compile the path tracer's numba kernels once per test run: the example scene
    ``examples/render/classic.toml`` (diffuse, conductor and every shape kind it holds) at 8 x 8
    pixels, one path per pixel, with both direct-light estimators."""
    import dataclasses

    from scatterkit.render import load_scene, render

    scene = load_scene(Path(__file__).resolve().parents[1] / "examples" / "render" / "classic.toml")
    settings = dataclasses.replace(scene.settings, width=8, height=8, spp=1, camera_spp=1,
                                   max_depth=3)
    scene = dataclasses.replace(scene, settings=settings)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for direct in ("camera", "light"):
            render(scene, seed=1, progress=False, direct=direct)
