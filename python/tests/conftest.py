"""Shared fixtures of the carpus Python tests.

Run through CTest (test Python.pytest, python/tests/run_pytest.cmake), or by hand:
    PYTHONPATH=<build>/python/module /usr/bin/python3 -m pytest -p no:cacheprovider python/tests
CARPUS_PYTHON_REFERENCE (the carpus_python_reference program) is set by CTest; without it the
C++ comparison tests are skipped.
"""
import os
import pathlib

import numpy as np
import pytest

import carpus

SOURCE_DIR = pathlib.Path(os.environ.get("CARPUS_SOURCE_DIR", pathlib.Path(__file__).resolve().parents[2]))
GENERATORS = SOURCE_DIR / "data" / "generators"

# The cube of data/generators/cube.obj (20 mm, 8 vertices, 6 quads, counter-clockwise seen from
# outside), made in Python.
CUBE_VERTICES = np.array(
    [[0, 0, 0], [0, 0, 20], [0, 20, 20], [0, 20, 0], [20, 0, 0], [20, 20, 0], [20, 20, 20], [20, 0, 20]],
    dtype=float,
)
CUBE_FACES = np.array(
    [[0, 1, 2, 3], [4, 5, 6, 7], [0, 4, 7, 1], [3, 2, 6, 5], [0, 3, 5, 4], [1, 7, 6, 2]], dtype=np.int64
)


@pytest.fixture(scope="session")
def cube_generator():
    return carpus.Polyhedron(CUBE_VERTICES, CUBE_FACES)


@pytest.fixture(scope="session")
def cube_surface(cube_generator):
    return carpus.ManifoldSurface.from_generator(cube_generator)


@pytest.fixture(scope="session")
def cube_query(cube_surface):
    return carpus.SurfaceQuery(cube_surface)


@pytest.fixture(scope="session")
def genus2_surface():
    return carpus.ManifoldSurface.from_generator(GENERATORS / "genus2.obj", levels=1)


@pytest.fixture(scope="session")
def reference_program():
    path = os.environ.get("CARPUS_PYTHON_REFERENCE")
    if not path:
        pytest.skip("CARPUS_PYTHON_REFERENCE not set (run through ctest)")
    if not os.access(path, os.X_OK):
        pytest.fail(f"CARPUS_PYTHON_REFERENCE={path} is not an executable")
    return path


def random_surface_points(surface, n, seed):
    """n uniform random (quad, s, t) of a surface, as three arrays."""
    rng = np.random.default_rng(seed)
    return rng.integers(0, surface.n_quads, n), rng.random(n), rng.random(n)
