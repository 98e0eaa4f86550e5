"""carpus.analysis through the bindings: two icosphere bones at a known gap (distance map against the
closed form, closest pair = the gap, contact areas against the spherical cap), smooth bones, scenes and the
batch, and the same numbers as `carpus analyze` on the same scene file."""
import json
import math
import os
import subprocess

import numpy as np
import pytest

import carpus
from carpus import analysis as an
from carpus import kinematics as kin
from conftest import cap_area, icosphere

R_A, R_B, GAP = 6.0, 5.0, 0.8


@pytest.fixture(scope="module")
def spheres():
    """Bone A (radius 6 at the origin) and bone B (radius 5), B posed so that its vertex in direction -u
    faces A's vertex in direction u across GAP (u: a vertex direction of the icosphere)."""
    VA, FA = icosphere(R_A, 5)
    VB, FB = icosphere(R_B, 5)
    u = VA[0] / R_A
    D = R_A + R_B + GAP
    pose_b = np.eye(4)
    pose_b[:3, 3] = D * u
    return an.Bone.from_mesh("A", VA, FA), an.Bone.from_mesh("B", VB, FB), u, D, pose_b


def test_bone_properties(spheres):
    A, B, _, _, _ = spheres
    V, F = icosphere(R_A, 5)
    assert A.name == "A" and not A.is_smooth and A.tessellation_error == 0 and A.surface is None
    assert np.array_equal(A.samples, V) and np.array_equal(A.triangles, F) and A.triangles.dtype == np.int32
    assert np.allclose(np.linalg.norm(A.normals, axis=1), 1) and (np.einsum("ij,ij->i", A.normals, V) > 0).all()
    f = A.closest_point([10.0, 0, 0])
    assert f["distance"] == pytest.approx(4.0, abs=2e-3) and f["triangle"] >= 0
    assert A.closest_point([10.0, 0, 0], max_distance=1.0) is None
    assert A.intersect([0, 0, 0], [0, 0, 1]) == pytest.approx(R_A, abs=2e-3)
    mesh_bone = an.Bone.from_mesh("mesh", carpus.Mesh(V, F))
    assert np.array_equal(mesh_bone.samples, V)


def test_distance_map_of_two_spheres(spheres):
    A, B, u, D, pose_b = spheres
    m = an.distance_map(A, None, [(B, pose_b)], max_distance=3.0, along_normal=True, threads=2)
    P = m.points
    assert np.array_equal(P, A.samples) and len(m) == len(P)
    exact = np.linalg.norm(P - D * u, axis=1) - R_B  # distance to the true sphere B
    near = exact < 2.9
    far = exact > 3.1
    assert near.sum() > 100 and far.sum() > 1000
    d = m.distance
    # The mesh of B lies inside its sphere: distances are no smaller, larger by at most its sagitta.
    assert (d[near] >= exact[near] - 1e-9).all() and (d[near] - exact[near]).max() < 2e-3
    assert np.isinf(d[far]).all() and (m.nearest[far] == -1).all() and (m.nearest[near] == 0).all()
    assert np.array_equal(m.closest[far], P[far])
    assert np.allclose(np.linalg.norm(m.closest[near] - D * u, axis=1), R_B, atol=2e-3)
    i = int(np.argmin(d))
    assert i == 0 and d[0] == pytest.approx(GAP, abs=1e-9)  # vertex facing vertex
    assert m.normal_distance[0] == pytest.approx(GAP, abs=1e-3)
    assert m.penetrating == 0 and m.max_distance == 3.0
    # Thread count and the pose representation do not change anything.
    m1 = an.distance_map(A, kin.RigidTransform(), [(B, kin.RigidTransform.from_matrix(pose_b))], max_distance=3.0,
                         threads=1)
    assert np.array_equal(m1.distance, d)
    # A moved instead of B: the same distances.
    back = np.eye(4)
    back[:3, 3] = -D * u
    m2 = an.distance_map(A, back, [(B, None)], max_distance=3.0)
    assert np.allclose(m2.distance[near], d[near], atol=1e-9)


def test_closest_pair_and_contact_areas(spheres):
    A, B, u, D, pose_b = spheres
    m = an.distance_map(A, None, [(B, pose_b)])
    c = an.closest_pair(A, None, B, pose_b, m)
    assert c.distance == pytest.approx(GAP, abs=1e-9) and not c.interpenetrating
    assert np.allclose(c.on_a, R_A * u, atol=1e-9) and np.allclose(c.on_b, (D - R_B) * u, atol=1e-9)
    assert an.closest_pair(A, None, B, pose_b).distance == pytest.approx(GAP, abs=1e-9)

    field = an.ContactField(A, None, B, pose_b, m)
    del m  # the field keeps the map alive
    import gc
    gc.collect()
    # Against the exact spherical cap. Both bones are meshes inscribed in their spheres, so the areas
    # come out a little small: B's mesh is up to ~2e-3 mm inside its sphere (distances that much larger;
    # dA/dt = 2 pi r_a (r_b + t) / D ~ 19 mm^2/mm) and A's flat triangles lose ~1e-4 of the area. The
    # refined field is always closer than the linear interpolation.
    for t, rel_linear, rel_refined in ((1.0, 0.015, 0.012), (2.0, 0.003, 0.0025)):
        expected = cap_area(R_A, R_B, D, t)
        linear = an.contact_region(field.map.points, A.triangles, field.map.distance, t, field.map.max_distance)
        refined = field.region(t)
        assert linear.area < expected and refined.area < expected
        assert linear.area == pytest.approx(expected, rel=rel_linear)
        assert refined.area == pytest.approx(expected, rel=rel_refined)
        assert abs(refined.area - expected) < abs(linear.area - expected)
        # The cap's centroid lies on the axis u.
        assert np.linalg.norm(np.cross(refined.centroid, u)) < 1e-3 and refined.threshold == t
        assert GAP < refined.mean_distance < t
    assert field.midpoint_queries > 0
    target = cap_area(R_A, R_B, D, 1.5)
    assert field.threshold_for_area(target) == pytest.approx(1.5, abs=0.01)
    lin = an.threshold_for_area(field.map.points, A.triangles, field.map.distance, target, field.map.max_distance)
    assert lin == pytest.approx(1.5, abs=0.02)
    assert field.threshold_for_area(1e6) is None
    assert an.contact_region(field.map.points, A.triangles, field.map.distance, 0.5).area == 0


def test_smooth_bones(genus2_surface):
    bone = an.Bone.from_surface("g2", genus2_surface, resolution=3)
    assert bone.is_smooth and bone.tessellation_error > 0 and isinstance(bone.surface, carpus.ManifoldSurface)
    q, s, t = bone.sample_sites
    assert np.allclose(genus2_surface.positions(q, s, t), bone.samples, atol=1e-12)
    # The bone against itself moved 1 mm along +x: sample p of A meets B's surface; the foot is exact.
    pose = np.eye(4)
    pose[0, 3] = 40.0
    m = an.distance_map(bone, None, [(bone, pose)], max_distance=math.inf, threads=2)
    assert np.isfinite(m.distance).all()
    query = carpus.SurfaceQuery(genus2_surface)
    r = query.closest_points(m.points - pose[:3, 3])
    assert np.allclose(m.distance, r["signed_distance"], atol=1e-9)


def test_analysis_errors(spheres):
    A, B, u, D, pose_b = spheres
    with pytest.raises(carpus.InvalidInput, match=r"^distance map of bone 'A': no other bone$"):
        an.distance_map(A, None, [])
    with pytest.raises(carpus.InvalidInput, match=r"^distance map: the maximum distance must be > 0 mm, got -1$"):
        an.distance_map(A, None, [(B, pose_b)], max_distance=-1)
    with pytest.raises(carpus.InvalidInput, match="others: item 0: expected a \\(Bone, pose\\) pair"):
        an.distance_map(A, None, [(1, 2)])
    bad = pose_b.copy()
    bad[0, 0] = 2
    with pytest.raises(carpus.InvalidInput, match=r"others\[0\] pose"):
        an.distance_map(A, None, [(B, bad)])
    with pytest.raises(carpus.InvalidInput, match="contact region: the threshold must be finite"):
        an.contact_region(A.samples, A.triangles, np.zeros(len(A.samples)), math.inf)
    with pytest.raises(carpus.InvalidInput, match=r"contact region: 3 distances for 10242 vertices"):
        an.contact_region(A.samples, A.triangles, np.zeros(3), 1.0)
    with pytest.raises(carpus.InvalidInput):
        an.Bone.from_mesh("empty", np.empty((0, 3)), [])
    m = an.distance_map(A, None, [(B, pose_b)])
    C = an.Bone.from_mesh("C", *icosphere(R_B, 2))
    with pytest.raises(carpus.InvalidInput, match="contact field: the distance map does not belong to bone 'C'"):
        an.ContactField(C, pose_b, A, None, m)


# ---- scenes -----------------------------------------------------------------------------------------------

def write_scene(folder):
    """Two icosphere meshes (PLY) and a scene with two positions; returns the scene path."""
    VA, FA = icosphere(R_A, 4)
    VB, FB = icosphere(R_B, 4)
    carpus.write_mesh(folder / "a.ply", VA, FA)
    carpus.write_mesh(folder / "b.ply", VB, FB)
    u = VA[0] / R_A
    rows = lambda c: [[1, 0, 0, c[0]], [0, 1, 0, c[1]], [0, 0, 1, c[2]], [0, 0, 0, 1]]
    scene = {
        "bones": {"A": {"mesh": "a.ply"}, "B": {"mesh": "b.ply"}},
        "positions": {
            "neutral": {"poses": {"B": rows(((R_A + R_B + GAP) * u).tolist())}},
            "apart": {"poses": {"B": rows(((R_A + R_B + 2 * GAP) * u).tolist())}},
        },
        "pairs": [["A", "B"]],
        "thresholds_mm": [1.0, 2.0],
        "target_area_mm2": 10.0,
    }
    path = folder / "scene.json"
    path.write_text(json.dumps(scene))
    return path


def without_timing(results):
    results = dict(results)
    results.pop("timing", None)
    return results


def test_scene_analysis(tmp_path):
    scene = an.read_scene(write_scene(tmp_path))
    assert scene.bone_names == ["A", "B"] and scene.positions == ["neutral", "apart"] and scene.pairs == [(0, 1)]
    assert scene.thresholds == [1.0, 2.0] and scene.target_area == 10.0
    result = an.analyze_scene(scene, threads=2)
    assert len(result) == 2 and result.pair_names == [("A", "B")]
    neutral, apart = result.results
    assert neutral["position"] == "neutral" and neutral["pair"] == ("A", "B")
    assert neutral["min_distance_mm"] == pytest.approx(GAP, abs=1e-9)
    assert apart["min_distance_mm"] == pytest.approx(2 * GAP, abs=1e-9)
    D = R_A + R_B + GAP
    for c, t, rel in zip(neutral["contacts"], (1.0, 2.0), (0.05, 0.01)):  # coarser meshes than above
        assert c["threshold_mm"] == t and c["area_mm2"] == pytest.approx(cap_area(R_A, R_B, D, t), rel=rel)
    assert result.at("apart", ("A", "B"))["min_distance_mm"] == apart["min_distance_mm"]
    kept = neutral["map"]
    assert isinstance(kept, an.KeptMap) and len(kept) == len(scene.bones[0].samples)
    # Independent recomputation through the lower-level functions: the same numbers, bit for bit.
    A, B = scene.bones
    pose_b = scene.poses[0][1]
    m = an.distance_map(A, scene.poses[0][0], [(B, pose_b)], max_distance=scene.max_distance)
    assert np.array_equal(m.distance, kept.distance)
    near = np.flatnonzero(np.isfinite(m.distance))
    assert len(near) > 0 and np.array_equal(kept.near_samples, near)
    assert np.array_equal(kept.near_closest, m.closest[near])
    assert kept.nbytes < m.points.nbytes  # far less than the full map's five arrays
    full = an.expand_map(scene, result, 0)
    for name in ("points", "normals", "distance", "nearest", "closest"):
        assert np.array_equal(getattr(full, name), getattr(m, name)), name
    with pytest.raises(carpus.InvalidInput, match="out of range"):
        an.expand_map(scene, result, 2)
    dropped = an.analyze_scene(scene, threads=1, keep_maps=False)
    assert dropped.results[0]["map"] is None
    with pytest.raises(carpus.InvalidInput, match="keepMaps"):
        an.expand_map(scene, dropped, 0)
    assert an.closest_pair(A, scene.poses[0][0], B, pose_b, m).distance == neutral["min_distance_mm"]
    field = an.ContactField(A, scene.poses[0][0], B, pose_b, m)
    assert field.region(2.0).area == neutral["contacts"][1]["area_mm2"]
    assert field.threshold_for_area(10.0) == neutral["threshold_for_target_mm"]

    js = json.loads(an.results_json(scene, result))
    assert js["results"][0]["min_distance_mm"] == neutral["min_distance_mm"]
    assert an.results_csv(scene, result).splitlines()[0].startswith("position,bone_a,bone_b,min_distance_mm")
    mesh = an.result_mesh(scene, result, 0)
    assert "distance_mm" in mesh.scalars and mesh.n_vertices == len(A.samples)
    files = an.write_report(tmp_path / "report", scene, result, pictures=False)
    assert (tmp_path / "report" / "results.json").exists() and len(files) >= 2
    assert json.loads((tmp_path / "report" / "results.json").read_text())["results"] == js["results"]
    with pytest.raises(carpus.InvalidInput, match="unknown bone 'X'"):
        scene.bone_index("X")
    bad = tmp_path / "bad.json"
    bad.write_text('{"bones": {"A": {"mesh": "missing.ply"}}, "positions": {"n": {}}, "pairs": "auto"}')
    with pytest.raises(carpus.InvalidInput, match="missing.ply"):
        an.read_scene(bad)


@pytest.fixture(scope="module")
def cli_program():
    path = os.environ.get("CARPUS_CLI")
    if not path:
        pytest.skip("CARPUS_CLI not set (run through ctest with the carpus CLI configured)")
    if not os.access(path, os.X_OK):
        pytest.skip(f"CARPUS_CLI={path} is not built (build the `carpus` target)")
    return path


def test_same_numbers_as_carpus_analyze(tmp_path, cli_program):
    """The Python suite and the C++ CLI on the same scene file: the same results.json, and the Python
    distance map's minimum equals the CLI's min_distance_mm."""
    path = write_scene(tmp_path)
    out = tmp_path / "cli"
    subprocess.run([cli_program, "analyze", str(path), "-o", str(out), "--no-pictures", "--no-meshes", "-q",
                    "--threads", "2"], check=True, capture_output=True, text=True)
    cli = json.loads((out / "results.json").read_text())
    scene = an.read_scene(path)
    result = an.analyze_scene(scene, threads=1)
    assert without_timing(json.loads(an.results_json(scene, result))) == without_timing(cli)
    A = an.Bone.from_mesh("A", carpus.read_mesh(tmp_path / "a.ply"))
    B = an.Bone.from_mesh("B", carpus.read_mesh(tmp_path / "b.ply"))
    for k, position in enumerate(scene.positions):
        m = an.distance_map(A, None, [(B, scene.poses[k][1])], max_distance=scene.max_distance)
        row = next(r for r in cli["results"] if r["position"] == position)
        assert an.closest_pair(A, None, B, scene.poses[k][1], m).distance == row["min_distance_mm"]
        assert m.distance.min() == pytest.approx(row["min_distance_mm"], abs=1e-12)
