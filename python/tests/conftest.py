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


def icosphere(radius, level):
    """Vertices (n, 3) and triangles (m, 3) of a sphere: the icosahedron subdivided `level` times, every
    vertex on the sphere (|v| = radius). Symmetric under x -> -x, so for every vertex direction u there is a
    vertex at -u. Triangles counter-clockwise seen from outside."""
    phi = (1 + 5 ** 0.5) / 2
    V = [[-1, phi, 0], [1, phi, 0], [-1, -phi, 0], [1, -phi, 0], [0, -1, phi], [0, 1, phi],
         [0, -1, -phi], [0, 1, -phi], [phi, 0, -1], [phi, 0, 1], [-phi, 0, -1], [-phi, 0, 1]]
    F = [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4], [11, 10, 2],
         [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5], [2, 4, 11],
         [6, 2, 10], [8, 6, 7], [9, 8, 1]]
    V = [np.array(v, float) / np.linalg.norm(v) for v in V]
    for _ in range(level):
        cache = {}

        def midpoint(i, j):
            key = (min(i, j), max(i, j))
            if key not in cache:
                m = V[i] + V[j]
                V.append(m / np.linalg.norm(m))
                cache[key] = len(V) - 1
            return cache[key]

        G = []
        for a, b, c in F:
            ab, bc, ca = midpoint(a, b), midpoint(b, c), midpoint(c, a)
            G += [[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]
        F = G
    return radius * np.array(V), np.array(F, dtype=np.int64)


def cap_area(r_a, r_b, center_distance, threshold):
    """Area of the part of sphere A (radius r_a, centre 0) closer than `threshold` to sphere B (radius r_b,
    centre at center_distance): a spherical cap, 2 pi r_a^2 (1 - cos theta0)."""
    cos0 = (r_a ** 2 + center_distance ** 2 - (r_b + threshold) ** 2) / (2 * r_a * center_distance)
    return 2 * np.pi * r_a ** 2 * (1 - min(1.0, cos0))
