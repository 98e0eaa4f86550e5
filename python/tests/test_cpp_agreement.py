"""The bindings give the same numbers as the C++ API: carpus_python_reference (python/tests/
cpp_reference.cpp) prints counts and values for a surface, recomputed here through Python."""
import subprocess

import numpy as np
import pytest

import carpus
from conftest import CUBE_FACES, CUBE_VERTICES, GENERATORS

CASES = [
    # generator, levels, k, resolution, query point, surface point
    ("cube.obj", 1, 2, 6, (31.0, 12.0, 7.0), (3, 0.3, 0.7)),
    ("genus1.obj", 1, 3, 4, (-5.0, 14.0, 3.5), (40, 0.8, 0.1)),
    ("tube.obj", 2, 2, 3, (2.0, 3.0, 4.0), (11, 0.5, 0.5)),
]


def run_reference(program, generator, levels, k, resolution, x, p):
    args = [program, str(GENERATORS / generator), str(levels), str(k), str(resolution)]
    args += [repr(v) for v in x] + [str(p[0]), repr(p[1]), repr(p[2])]
    out = subprocess.run(args, check=True, capture_output=True, text=True).stdout
    values = {}
    for line in out.splitlines():
        key, *rest = line.split()
        values[key] = [float(v) for v in rest] if len(rest) > 1 else float(rest[0])
    return values


@pytest.mark.parametrize("generator, levels, k, resolution, x, p", CASES)
def test_same_numbers_as_the_cpp_api(reference_program, generator, levels, k, resolution, x, p):
    ref = run_reference(reference_program, generator, levels, k, resolution, x, p)
    S = carpus.ManifoldSurface.from_generator(GENERATORS / generator, levels=levels, k=k)
    V, T, _, _ = S.tessellate(resolution)
    assert S.n_quads == ref["quads"] and S.n_charts == ref["charts"]
    assert len(V) == ref["tessellation_vertices"] and len(T) == ref["tessellation_triangles"]
    assert S.partition_of_unity_error(1000, 1) == ref["partition_of_unity_error"]

    c = carpus.SurfaceQuery(S).closest_point(x)
    assert c["distance"] == pytest.approx(ref["closest_distance"], rel=0, abs=1e-12)
    assert c["signed_distance"] == pytest.approx(ref["closest_signed_distance"], rel=0, abs=1e-12)
    assert np.allclose(c["position"], ref["closest_position"], rtol=0, atol=1e-12)

    q, s, t = p
    assert S.position(q, s, t).tolist() == ref["position"]  # printed with 17 digits: exact
    g = S.curvature(q, s, t)
    assert g["normal"].tolist() == ref["normal"]
    assert g["k1"] == ref["k1"] and g["k2"] == ref["k2"]


def test_cube_made_in_python_equals_the_bundled_file(cube_surface):
    from_file = carpus.ManifoldSurface.from_generator(GENERATORS / "cube.obj")
    assert np.array_equal(from_file.generator_positions, CUBE_VERTICES)
    assert from_file.generator.faces == CUBE_FACES.tolist()
    assert np.array_equal(from_file.control_points, cube_surface.control_points)
