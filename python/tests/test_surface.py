"""Manifold surfaces through the bindings: generator topology, partition of unity, evaluation,
tessellation, continuity, closest points and ray casts, save/load, and InvalidInput errors."""
import math
import pickle

import numpy as np
import pytest

import carpus
from conftest import CUBE_FACES, CUBE_VERTICES, GENERATORS, random_surface_points


# ---- generator polyhedra ---------------------------------------------------------------------------

def test_cube_generator_counts(cube_generator):
    P = cube_generator
    assert (P.n_vertices, P.n_faces, P.n_edges) == (8, 6, 12)
    assert P.genus == 0 and P.euler_characteristic == 2
    assert P.is_closed and P.is_all_quads and P.n_components == 1 and P.n_boundary_loops == 0
    assert np.array_equal(P.vertices, CUBE_VERTICES)
    assert P.faces == CUBE_FACES.tolist()
    assert np.array_equal(P.valences, np.full(8, 3))


def test_faces_as_lists_or_arrays_give_the_same_polyhedron():
    a = carpus.Polyhedron(CUBE_VERTICES, CUBE_FACES)
    b = carpus.Polyhedron(CUBE_VERTICES.tolist(), [list(map(int, f)) for f in CUBE_FACES])
    assert a.faces == b.faces and np.array_equal(a.vertices, b.vertices)


@pytest.mark.parametrize("name, genus, loops", [("cube", 0, 0), ("genus1", 1, 0), ("genus2", 2, 0),
                                                ("tube", 0, 1), ("octahedron", 0, 0)])
def test_bundled_generators(name, genus, loops):
    P = carpus.Polyhedron.read(GENERATORS / f"{name}.obj")
    assert P.genus == genus and P.n_boundary_loops == loops
    S = carpus.ManifoldSurface.from_generator(P)
    assert S.genus == genus
    assert S.partition_of_unity_error(2000) <= 1e-13


# ---- partition of unity, evaluation --------------------------------------------------------------

def test_partition_of_unity_on_a_cube_made_in_python(cube_surface):
    S = cube_surface
    assert S.n_quads == 24 and S.n_charts == 26
    # The library's own measure ...
    assert S.partition_of_unity_error(samples=20000, seed=7) <= 1e-13
    # ... and the same quantity computed here from the weights at random points.
    worst = 0.0
    for q, s, t in zip(*random_surface_points(S, 3000, 1)):
        w, charts = S.partition_of_unity(int(q), float(s), float(t))
        assert np.all(w >= 0) and np.all(w <= 1 + 1e-15)
        assert len(set(charts.tolist())) == 4
        worst = max(worst, abs(w.sum() - 1.0))
    assert worst <= 1e-13


def test_vectorised_evaluation_matches_single_points(cube_surface):
    S = cube_surface
    q, s, t = random_surface_points(S, 200, 2)
    X = S.positions(q, s, t)
    N = S.normals(q, s, t)
    J = S.evaluate_many(q, s, t)
    C = S.curvatures(q, s, t)
    assert X.shape == (200, 3) and N.shape == (200, 3)
    for i in range(0, 200, 17):
        args = int(q[i]), float(s[i]), float(t[i])
        assert np.array_equal(X[i], S.position(*args))
        assert np.array_equal(N[i], S.normal(*args))
        jet = S.evaluate(*args)
        for key in ("position", "du", "dv", "duu", "duv", "dvv"):
            assert np.array_equal(J[key][i], jet[key])
        c = S.curvature(*args)
        assert C["k1"][i] == c["k1"] and C["k2"][i] == c["k2"]
    assert np.allclose(np.linalg.norm(N, axis=1), 1.0, atol=1e-14)
    # Order-2 jets and order-0 positions take different code paths since the evaluation is templated
    # on the derivative order (b07ea2a): equal to rounding (~4e-15 mm), not bit for bit.
    assert np.allclose(J["position"], X, rtol=0, atol=1e-13)
    # Broadcasting a scalar quad / s / t.
    assert np.array_equal(S.positions(3, s[:5], 0.25), np.array([S.position(3, float(x), 0.25) for x in s[:5]]))
    assert S.evaluate(0, 0.5, 0.5, order=0).keys() == {"position"}


def test_derivatives_match_finite_differences(cube_surface):
    S = cube_surface
    h = 1e-5
    for q, s, t in [(0, 0.5, 0.5), (5, 0.3, 0.6), (17, 0.7, 0.45)]:
        jet = S.evaluate(q, s, t)
        du = (S.position(q, s + h, t) - S.position(q, s - h, t)) / (2 * h)
        dv = (S.position(q, s, t + h) - S.position(q, s, t - h)) / (2 * h)
        assert np.allclose(jet["du"], du, atol=1e-6 * np.linalg.norm(du))
        assert np.allclose(jet["dv"], dv, atol=1e-6 * np.linalg.norm(dv))
        n = np.cross(jet["du"], jet["dv"])
        assert np.allclose(S.normal(q, s, t), n / np.linalg.norm(n), atol=1e-12)


def test_curvature_frame(cube_surface):
    S = cube_surface
    q, s, t = random_surface_points(S, 100, 3)
    C = S.curvatures(q, s, t)
    assert np.all(C["k1"] >= C["k2"])
    assert np.allclose(C["mean"], 0.5 * (C["k1"] + C["k2"]), rtol=0, atol=1e-15)
    assert np.allclose(C["gaussian"], C["k1"] * C["k2"], rtol=0, atol=1e-15)
    for a, b in [("d1", "d2"), ("d1", "normal"), ("d2", "normal")]:
        assert np.abs(np.einsum("ij,ij->i", C[a], C[b])).max() < 1e-9
    # A convex blob with outward normals: positive mean curvature, below 1 / (5 mm).
    assert np.all(C["mean"] > 0) and np.all(C["k1"] < 0.2)


def test_tessellation_is_on_the_surface(cube_surface):
    S = cube_surface
    V, T, N, sites = S.tessellate(6)
    # 24 quads, 6 x 6 cells: shared grid vertices = 24 * 36 + 2 (Euler: V - E + F = 2, F = 24 * 72).
    assert T.shape == (24 * 72, 3) and T.dtype == np.int32
    assert V.shape == (24 * 36 + 2, 3) and N.shape == V.shape
    assert np.array_equal(S.positions(*sites), V)
    assert np.allclose(S.normals(*sites), N, atol=1e-15)
    # Watertight and outward: every directed edge has its reverse, the volume is positive.
    edges = {(int(a), int(b)) for tri in T for a, b in zip(tri, np.roll(tri, -1))}
    assert all((b, a) in edges for a, b in edges)
    volume = np.einsum("ij,ij->i", V[T[:, 0]], np.cross(V[T[:, 1]], V[T[:, 2]])).sum() / 6
    assert 2000 < volume < 3200  # a rounded cube: its extent along the axes is 16.8 mm, not 20
    # The same volume from the kinematics layer's mass properties (divergence theorem in C++).
    assert carpus.kinematics.inertial_properties(V, T).volume == pytest.approx(volume, rel=1e-12)
    mesh = S.tessellate_mesh(6, curvature_scalars=True)
    assert mesh.n_vertices == len(V) and np.array_equal(mesh.vertices, V)
    assert list(mesh.scalars) == ["mean_curvature", "gaussian_curvature"]
    assert np.array_equal(mesh.face_array(), T)
    assert carpus.tessellate(S, 6)[0].shape == V.shape


def test_continuity_jumps_of_a_c2_surface(cube_surface, genus2_surface):
    for S in (cube_surface, genus2_surface):
        r = S.continuity()
        assert r["max_order"] == 2 and r["edge_points"] > 0 and r["jumps"].shape == (3,)
        assert r["jumps"][0] <= 1e-12 and r["jumps"][1] <= 1e-10 and r["jumps"][2] <= 1e-8
        assert np.array_equal(carpus.measure_continuity(S)["jumps"], r["jumps"])


def test_c_infinity_surface():
    S = carpus.ManifoldSurface.from_generator(CUBE_VERTICES, CUBE_FACES, k=math.inf)
    assert S.options["k"] == math.inf and S.options["degree"] == 5 and S.options["grid"] == 6
    assert carpus.ManifoldSurface.from_generator(CUBE_VERTICES, CUBE_FACES, k="inf").options == S.options
    assert S.partition_of_unity_error(5000) <= 1e-13
    r = S.continuity(max_order=4)
    assert r["jumps"].shape == (5,) and r["jumps"][:3].max() <= 1e-8


def test_options_reach_the_surface():
    S = carpus.ManifoldSurface.from_generator(CUBE_VERTICES, CUBE_FACES, levels=2, k=3, degree=5, grid=7)
    o = S.options
    assert (o["levels"], o["k"], o["degree"], o["grid"]) == (2, 3, 5, 7)
    assert S.n_quads == 6 * 16 and S.n_control_points == S.n_charts * 49
    assert S.control_points.shape == (S.n_control_points, 3)


# ---- save / load ---------------------------------------------------------------------------------

def test_surface_file_round_trip_is_bit_exact(cube_surface, tmp_path):
    S = cube_surface
    path = tmp_path / "cube.surface"
    S.save(path)
    R = carpus.ManifoldSurface.load(path)
    R2 = carpus.read_surface(str(path))
    q, s, t = random_surface_points(S, 500, 4)
    assert np.array_equal(R.positions(q, s, t), S.positions(q, s, t))
    assert np.array_equal(R2.control_points, S.control_points)
    assert R.options == S.options
    assert np.array_equal(carpus.ManifoldSurface.from_text(S.to_text()).positions(q, s, t), S.positions(q, s, t))
    P = pickle.loads(pickle.dumps(S))
    assert np.array_equal(P.positions(q, s, t), S.positions(q, s, t))


def test_geometry_setters(cube_surface):
    S = pickle.loads(pickle.dumps(cube_surface))
    S.set_generator_positions(2 * CUBE_VERTICES)
    assert np.allclose(S.position(0, 0.5, 0.5), 2 * cube_surface.position(0, 0.5, 0.5), atol=1e-12)
    with pytest.raises(carpus.InvalidInput, match="generator positions"):
        S.set_generator_positions(CUBE_VERTICES[:7])


# ---- closest points ----------------------------------------------------------------------------------

def test_closest_points_recover_normal_offsets(cube_surface, cube_query):
    S, Q = cube_surface, cube_query
    rng = np.random.default_rng(5)
    q, s, t = random_surface_points(S, 400, 6)
    feet = S.positions(q, s, t)
    d = rng.uniform(-2.0, 2.0, len(q))
    X = feet + d[:, None] * S.normals(q, s, t)
    r = Q.closest_points(X)
    assert np.all(r["status"] == int(carpus.Status.Success))
    assert np.abs(r["distance"] - np.abs(d)).max() <= 1e-9
    assert np.abs(r["signed_distance"] - d).max() <= 1e-9
    assert np.abs(r["position"] - feet).max() <= 1e-8
    assert np.allclose(S.positions(r["quad"], r["s"], r["t"]), r["position"], atol=1e-12)
    # Single queries give the same answers; so do other thread counts and warm starts.
    for i in range(0, 400, 37):
        c = Q.closest_point(X[i])
        assert c["distance"] == pytest.approx(r["distance"][i], abs=1e-12)
        assert c["status"] == carpus.Status.Success
    r1 = Q.closest_points(X, threads=1)
    for key in ("distance", "signed_distance", "quad", "s", "t", "position", "normal"):
        assert np.array_equal(r1[key], r[key]), key
    warm = Q.closest_points(X, seeds=(r["quad"], r["s"], r["t"]))
    assert np.abs(warm["distance"] - r["distance"]).max() <= 1e-12


def test_certified_warm_start_is_global_from_any_seed(genus2_surface):
    # Every seed in one quad, most of them far from their point's foot: the certified warm start
    # gives the cold (global) answers, on any thread count.
    S = genus2_surface
    Q = carpus.SurfaceQuery(S)
    q, s, t = random_surface_points(S, 300, 12)
    d = np.random.default_rng(4).uniform(-1.0, 1.0, len(q))
    X = S.positions(q, s, t) + d[:, None] * S.normals(q, s, t)
    cold = Q.closest_points(X)
    seeds = (np.zeros(len(q), dtype=np.int64), np.full(len(q), 0.5), np.full(len(q), 0.5))
    certified = Q.closest_points(X, seeds=seeds, certified=True, threads=1)
    assert np.abs(certified["distance"] - cold["distance"]).max() <= 1e-9
    assert np.all(certified["distance"] <= cold["distance"] + 1e-12)
    again = Q.closest_points(X, seeds=seeds, certified=True, threads=2)
    assert np.array_equal(again["distance"], certified["distance"])


def test_exact_query_is_never_farther_and_agrees_where_the_distance_is_not_flat(genus2_surface):
    # exact=True refines every candidate that could beat the best: never farther than the default,
    # the same answers at points close to the surface (short candidate lists), stationary feet.
    S = genus2_surface
    default, exact = carpus.SurfaceQuery(S), carpus.SurfaceQuery(S, exact=True)
    q, s, t = random_surface_points(S, 400, 21)
    d = np.random.default_rng(6).uniform(-3.0, 3.0, len(q))
    X = S.positions(q, s, t) + d[:, None] * S.normals(q, s, t)
    a, b = default.closest_points(X), exact.closest_points(X)
    assert np.all(b["distance"] <= a["distance"] + 1e-12)
    near = np.abs(d) < 0.2
    assert near.sum() > 10
    assert np.abs(a["distance"][near] - b["distance"][near]).max() <= 1e-9
    assert np.all(b["status"] == 0)
    residual = X - b["position"]
    tangential = residual - np.sum(residual * b["normal"], axis=1)[:, None] * b["normal"]
    assert np.abs(tangential).max() <= 1e-8


def test_foot_models_seed_warm_queries_to_the_same_answers(genus2_surface):
    # keep_models=True returns the surface's model at each foot; models=... seeds the next warm
    # queries from them (one evaluation fewer each): the same answers as seeds=(quads, s, t), over a
    # chain of moves, and bad combinations refused.
    S = genus2_surface
    Q = carpus.SurfaceQuery(S)
    q, s, t = random_surface_points(S, 500, 31)
    rng = np.random.default_rng(12)
    X = S.positions(q, s, t) + rng.uniform(-2.0, 2.0, len(q))[:, None] * S.normals(q, s, t)
    cold = Q.closest_points(X, keep_models=True)
    models = cold["models"]
    assert isinstance(models, carpus.FootModels) and len(models) == len(X)
    fq, fs, ft = models.feet()
    assert np.array_equal(fq, cold["quad"]) and np.array_equal(fs, cold["s"])
    assert "500 feet" in repr(models)
    seeds = (cold["quad"], cold["s"], cold["t"])
    for _ in range(3):
        step = rng.normal(size=X.shape)
        X = X + 0.05 * step / np.linalg.norm(step, axis=1)[:, None]
        a = Q.closest_points(X, seeds=seeds)
        b = Q.closest_points(X, models=models, keep_models=True)
        assert np.abs(a["distance"] - b["distance"]).max() <= 1e-10
        assert np.all(b["status"] == 0)
        seeds, models = (a["quad"], a["s"], a["t"]), b["models"]
    # Bare seeds can start a chain of models too.
    c = Q.closest_points(X, seeds=seeds, keep_models=True)
    assert len(c["models"]) == len(X)
    with pytest.raises(carpus.InvalidInput, match="not both"):
        Q.closest_points(X, seeds=seeds, models=models)
    # Certified queries take models too: the global answers, and their own models for the next call.
    cold_now = Q.closest_points(X)
    g = Q.closest_points(X, models=models, certified=True, keep_models=True)
    assert np.all(g["distance"] <= cold_now["distance"] + 1e-12)
    assert np.abs(g["distance"] - cold_now["distance"]).max() <= 1e-9
    assert len(g["models"]) == len(X)
    g2 = Q.closest_points(X, models=g["models"], certified=True, threads=2)
    assert np.abs(g2["distance"] - g["distance"]).max() <= 1e-12
    h = Q.closest_points(X, seeds=seeds, certified=True, keep_models=True)
    assert np.abs(h["distance"] - g["distance"]).max() <= 1e-12 and len(h["models"]) == len(X)
    with pytest.raises(carpus.InvalidInput, match="seeds for"):
        Q.closest_points(X[:10], models=models)


def test_closest_points_genus2_distance_map(genus2_surface):
    S = genus2_surface
    Q = carpus.SurfaceQuery(S, resolution=4)
    q, s, t = random_surface_points(S, 300, 8)
    d = np.random.default_rng(9).uniform(-0.5, 0.5, len(q))
    X = S.positions(q, s, t) + d[:, None] * S.normals(q, s, t)
    r = Q.closest_points(X)
    assert np.abs(r["signed_distance"] - d).max() <= 1e-9
    # The smooth distance is within the tessellation error of the raw mesh distance.
    for i in range(0, 300, 29):
        mesh_distance, triangle = Q.tessellation_distance(X[i])
        assert triangle >= 0
        assert abs(mesh_distance - r["distance"][i]) <= Q.tessellation_error + 1e-6


def test_ray_cast(cube_query):
    Q = cube_query
    c = Q.closest_point([30.0, 10.0, 10.0])
    h = Q.intersect([40.0, 10.0, 10.0], [-2.0, 0.0, 0.0])
    assert h["hit"] and h["status"] == carpus.Status.Success
    assert np.allclose(h["position"], c["position"], atol=1e-9)
    assert h["ray_t"] == pytest.approx(40.0 - c["position"][0], abs=1e-9)
    assert np.allclose(h["normal"], [1, 0, 0], atol=1e-9)
    miss = Q.intersect([40.0, 10.0, 10.0], [1.0, 0.0, 0.0])
    assert not miss["hit"]
    inside = Q.intersect([10.0, 10.0, 10.0], [0.0, 0.0, 1.0])
    assert inside["hit"] and inside["position"][2] > 10


# ---- errors -----------------------------------------------------------------------------------------

def test_invalid_input_is_a_value_error_with_the_message():
    assert issubclass(carpus.InvalidInput, ValueError)
    faces = CUBE_FACES.copy()
    faces[0] = [0, 1, 1, 3]  # repeated vertex
    with pytest.raises(carpus.InvalidInput, match="face 0 has a repeated vertex 1"):
        carpus.Polyhedron(CUBE_VERTICES, faces)
    with pytest.raises(ValueError, match="repeated vertex"):
        carpus.ManifoldSurface.from_generator(CUBE_VERTICES, faces)


def test_nan_queries_raise(cube_query):
    with pytest.raises(carpus.InvalidInput, match=r"query point 0 has a non-finite coordinate \(nan, 0, 0\)"):
        cube_query.closest_point([math.nan, 0.0, 0.0])
    X = np.zeros((5, 3))
    X[3, 1] = math.inf
    with pytest.raises(carpus.InvalidInput, match="query point 3 has a non-finite coordinate"):
        cube_query.closest_points(X)
    with pytest.raises(carpus.InvalidInput, match=r"ray cast: origin \(nan, 0, 0\) has a non-finite coordinate"):
        cube_query.intersect([math.nan, 0, 0], [1, 0, 0])
    X[3, 1] = -1e160  # finite, but its squared distance would overflow
    with pytest.raises(carpus.InvalidInput, match=r"query point 3 \(0, -1e\+160, 0\) has a coordinate beyond 1e150 mm"):
        cube_query.closest_points(X)


def test_bad_arguments_raise_invalid_input(cube_surface, cube_query):
    S = cube_surface
    with pytest.raises(carpus.InvalidInput, match=r"points: expected an \(n, 3\) array, got shape \(4, 2\)"):
        cube_query.closest_points(np.zeros((4, 2)))
    with pytest.raises(carpus.InvalidInput, match=r"quad 24 out of range \[0, 24\)"):
        S.position(24, 0.5, 0.5)
    with pytest.raises(carpus.InvalidInput, match=r"surface point 1: s = 1.5 outside \[0, 1\]"):
        S.positions([0, 1], [0.5, 1.5], [0.5, 0.5])
    with pytest.raises(carpus.InvalidInput, match="quads: expected integers"):
        S.positions([0.5], [0.5], [0.5])
    with pytest.raises(carpus.InvalidInput, match="has 2 entries, expected 3"):
        S.positions([0, 1, 2], [0.5, 0.5], [0.5, 0.5, 0.5])
    with pytest.raises(carpus.InvalidInput, match="surface continuity k"):
        carpus.ManifoldSurface.from_generator(CUBE_VERTICES, CUBE_FACES, k=0)
    with pytest.raises(carpus.InvalidInput, match="surface levels must be in"):
        carpus.ManifoldSurface.from_generator(CUBE_VERTICES, CUBE_FACES, levels=0)
    with pytest.raises(carpus.InvalidInput, match="tessellation resolution"):
        S.tessellate(0)
    with pytest.raises(carpus.InvalidInput, match="evaluation order"):
        S.evaluate(0, 0.5, 0.5, order=3)


def test_docstrings_name_shapes_and_units():
    for obj in (carpus.read_mesh, carpus.write_mesh, carpus.read_point_cloud, carpus.ManifoldSurface.from_generator,
                carpus.ManifoldSurface.positions, carpus.ManifoldSurface.tessellate, carpus.SurfaceQuery.closest_points,
                carpus.SurfaceQuery.intersect, carpus.kinematics.helical_axis, carpus.kinematics.inertial_properties):
        assert obj.__doc__ and len(obj.__doc__) > 60, obj
    assert "(n, 3)" in carpus.SurfaceQuery.closest_points.__doc__
    assert "mm" in carpus.SurfaceQuery.closest_points.__doc__


def test_empty_inputs_give_empty_outputs(cube_surface, cube_query):
    assert cube_surface.positions([], [], []).shape == (0, 3)
    r = cube_query.closest_points(np.zeros((0, 3)))
    assert r["distance"].shape == (0,) and r["position"].shape == (0, 3)
    with pytest.raises(carpus.InvalidInput, match="s has 0 entries, expected 2"):
        cube_surface.positions([0, 1], [], [0.5])
