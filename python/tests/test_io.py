"""Mesh and point-cloud files through the bindings: round trips in tmp_path, errors naming the file."""
import os

import numpy as np
import pytest

import carpus
from conftest import CUBE_FACES, CUBE_VERTICES, GENERATORS


@pytest.fixture(scope="module")
def tessellation_mesh(cube_surface):
    return cube_surface.tessellate_mesh(5, curvature_scalars=True)


@pytest.mark.parametrize("name, options", [
    ("mesh.ply", {}), ("mesh_ascii.ply", {"ply_ascii": True}), ("mesh.obj", {}),
    ("mesh.vtk", {}), ("mesh_binary.vtk", {"vtk_binary": True}),
])
def test_mesh_round_trip_is_exact(tmp_path, tessellation_mesh, name, options):
    M = tessellation_mesh
    path = tmp_path / name
    carpus.write_mesh(path, M, **options)
    R = carpus.read_mesh(path)
    assert np.array_equal(R.vertices, M.vertices)
    assert R.faces == M.faces
    assert np.array_equal(R.normals, M.normals)
    if not name.endswith(".obj"):  # OBJ has no per-vertex scalars
        assert list(R.scalars) == ["mean_curvature", "gaussian_curvature"]
        for key in R.scalars:
            assert np.array_equal(R.scalars[key], M.scalars[key])
    # read_vertex_data=False drops normals and scalars; unit_scale scales coordinates only.
    plain = carpus.read_mesh(str(path), unit_scale=0.001, read_vertex_data=False)
    assert plain.normals.shape == (0, 3) and plain.scalars == {}
    assert np.allclose(plain.vertices, 0.001 * M.vertices, rtol=1e-15, atol=0)


def test_stl_round_trip_in_float32(tmp_path, tessellation_mesh):
    M = tessellation_mesh
    carpus.write_mesh(tmp_path / "mesh.stl", M)
    R = carpus.read_mesh(tmp_path / "mesh.stl")
    assert R.n_faces == M.n_faces
    tri = R.face_array()
    assert np.allclose(R.vertices[tri], M.vertices[M.face_array()].astype(np.float32), rtol=0, atol=1e-5)


def test_arrays_and_mixed_polygons(tmp_path):
    V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0.5, 1.5, 0]], float)
    F = [[0, 1, 2, 3], [3, 2, 4]]
    path = tmp_path / "mixed.obj"
    carpus.write_mesh(path, V, F, scalars=None)
    R = carpus.read_mesh(path)
    assert R.faces == F and np.array_equal(R.vertices, V)
    with pytest.raises(carpus.InvalidInput, match="face 1 has 3 vertices"):
        R.face_array()
    m = carpus.Mesh(V, F, scalars={"height": V[:, 1]})
    carpus.write_mesh(tmp_path / "mixed.ply", m)
    assert np.array_equal(carpus.read_mesh(tmp_path / "mixed.ply").scalars["height"], V[:, 1])
    assert "5 vertices, 2 faces" in repr(m)


def test_parse_mesh_from_bytes():
    data = (GENERATORS / "cube.obj").read_bytes()
    M = carpus.parse_mesh(data, "cube.obj")
    assert np.array_equal(M.vertices, CUBE_VERTICES) and M.faces == CUBE_FACES.tolist()
    assert carpus.is_mesh_file_extension("a.PLY") and not carpus.is_mesh_file_extension("a.xyz")


def test_generator_round_trip_through_a_file(tmp_path, cube_generator, cube_surface):
    carpus.write_mesh(tmp_path / "gen.ply", cube_generator.to_mesh())
    S = carpus.ManifoldSurface.from_generator(tmp_path / "gen.ply")
    assert np.array_equal(S.control_points, cube_surface.control_points)
    assert carpus.read_polyhedron(tmp_path / "gen.ply").genus == 0


def test_point_cloud_round_trip(tmp_path):
    rng = np.random.default_rng(11)
    P = rng.normal(size=(50, 3)) * 17.0
    N = rng.normal(size=(50, 3))
    N /= np.linalg.norm(N, axis=1)[:, None]
    for name in ("cloud.xyz", "cloud.csv", "cloud.txt"):
        carpus.write_point_cloud(tmp_path / name, P)
        assert np.array_equal(carpus.read_point_cloud(tmp_path / name), P)
    carpus.write_point_cloud(tmp_path / "normals.xyz", P, N)
    points, normals = carpus.read_point_cloud_with_normals(tmp_path / "normals.xyz")
    assert np.array_equal(points, P) and np.array_equal(normals, N)
    assert carpus.read_point_cloud_with_normals(tmp_path / "cloud.xyz")[1] is None
    assert np.array_equal(carpus.read_point_cloud(tmp_path / "cloud.xyz", unit_scale=2.0), 2 * P)


def test_file_errors_name_the_file(tmp_path):
    missing = tmp_path / "missing.ply"
    with pytest.raises(carpus.InvalidInput, match="missing.ply"):
        carpus.read_mesh(missing)
    bad = tmp_path / "bad.obj"
    bad.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 x\n")
    with pytest.raises(carpus.InvalidInput, match=r"bad.obj: line 4"):
        carpus.read_mesh(bad)
    # An invalid mesh is rejected before anything is written.
    out = tmp_path / "out.ply"
    with pytest.raises(carpus.InvalidInput, match="out.ply"):
        carpus.write_mesh(out, CUBE_VERTICES, [[0, 1, 9]])
    assert not out.exists() and os.listdir(tmp_path) == sorted(["bad.obj"])
    cloud = tmp_path / "cloud.xyz"
    cloud.write_text("1 2 3\n4 5\n")
    with pytest.raises(carpus.InvalidInput, match="cloud.xyz: line 2"):
        carpus.read_point_cloud(cloud)
    with pytest.raises(carpus.InvalidInput, match="non-finite|finite"):
        carpus.write_point_cloud(tmp_path / "nan.xyz", np.array([[0, np.nan, 0]]))
