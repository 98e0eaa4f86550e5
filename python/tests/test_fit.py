"""carpus.fit through the bindings: a phantom lunate sampled like a CT scan, fitted (RMS below 0.05 mm,
the fitted surface within a tenth of a millimetre of the truth), and registered back after a known rigid
motion (rotation recovered to 0.1 degree); errors carry the C++ messages."""
import math

import numpy as np
import pytest

import carpus
from carpus import fit
from carpus import kinematics as kin


def rotation(axis, degrees):
    return kin.rotation_from_angle_axis(np.asarray(axis, float) / np.linalg.norm(axis), math.radians(degrees))


@pytest.fixture(scope="module")
def lunate():
    return fit.make_shape("lunate")


@pytest.fixture(scope="module")
def lunate_points(lunate):
    return fit.sample_ct(lunate, spacing_mm=0.3)


@pytest.fixture(scope="module")
def lunate_fit(lunate, lunate_points):
    return fit.fit_surface(lunate_points, fit.phantom_generator(lunate))


def test_phantom_helpers(lunate, lunate_points):
    assert "lunate" in fit.shape_names() and lunate.name == "lunate" and not lunate.is_open and lunate.genus == 0
    G = fit.phantom_generator(lunate)
    assert isinstance(G, carpus.Polyhedron) and G.is_closed and G.is_all_quads and G.genus == 0
    assert np.abs(lunate.signed_distance(G.vertices)).max() < 1e-9  # generator vertices lie on the truth
    P = lunate_points
    assert P.ndim == 2 and P.shape[1] == 3 and len(P) > 500
    assert np.abs(lunate.signed_distance(P)).max() < 1e-9  # noise-free contour points are on the truth
    # Slices 1 mm apart: the z coordinates take few distinct values, 1 mm apart.
    z = np.unique(np.round(P[:, 2], 9))
    assert np.allclose(np.diff(z), 1.0, atol=1e-9)
    d = fit.sample_ct(lunate, spacing_mm=0.3, details=True)
    assert np.array_equal(d["points"], P) and d["n_surface_points"] == len(P) and d["n_spurious_points"] == 0
    noisy = fit.sample_ct(lunate, spacing_mm=0.3, noise_mm=0.05, seed=3)
    assert 0.02 < np.abs(lunate.signed_distance(noisy)).mean() < 0.06
    assert np.array_equal(noisy, fit.sample_ct(lunate, spacing_mm=0.3, noise_mm=0.05, seed=3))  # deterministic
    top = lunate.support([0, 0, 1])
    truth = lunate.truth_mesh(0.25)
    assert top >= truth.vertices[:, 2].max() - 1e-9 and top == pytest.approx(truth.vertices[:, 2].max(), abs=0.01)
    assert top > P[:, 2].max() - 1e-9 and top < lunate.bounding_box[1][2]


def test_fit_phantom_lunate(lunate, lunate_points, lunate_fit):
    r = lunate_fit
    assert r.status == carpus.Status.Success, r.message
    assert r.final.rms_mm < 0.05
    assert r.final.max_mm >= r.final.p95_mm >= r.final.mean_mm > 0 and r.final.ci95_mm > 0
    assert [l.level for l in r.levels][-3:] == [1, 2, 3]
    assert r.levels[-1].rms_mm <= r.levels[0].rms_mm
    # The reported distances are those of the smooth surface (recomputed with a SurfaceQuery) ...
    assert r.distances.shape == (len(lunate_points),)
    d = carpus.SurfaceQuery(r.surface).closest_points(lunate_points)["distance"]
    assert np.allclose(d, r.distances, rtol=0, atol=1e-6)
    assert r.final.rms_mm == pytest.approx(math.sqrt(np.mean(r.distances ** 2)), rel=1e-9)
    stats = fit.distance_statistics(r.distances)
    assert stats.rms_mm == pytest.approx(r.final.rms_mm, rel=1e-12) and stats.max_mm == r.final.max_mm
    # ... and the surface is near the truth between the data too (tessellation vertices; the largest
    # errors, ~0.35 mm, are between the last slices and the caps where a CT has no data).
    truth_error = np.abs(lunate.signed_distance(r.surface.tessellate(3)[0]))
    assert np.median(truth_error) < 0.02 and truth_error.max() < 0.5
    q, s, t = r.feet
    assert len(q) == len(lunate_points) and q.min() >= 0 and q.max() < r.surface.n_quads
    summary = r.as_dict()
    assert summary["status"] == "Success" and summary["final"]["rms_mm"] == r.final.rms_mm
    # The matching generator covers the data: no warning.
    assert r.uncovered_fraction < 0.01 and r.uncovered_distance_mm > 0.5 and r.warnings == []
    assert summary["warnings"] == [] and summary["uncovered_fraction"] == r.uncovered_fraction


def test_fit_seed_scheme_and_levels(lunate, lunate_points):
    r = fit.fit_surface(lunate_points[::2], fit.phantom_generator(lunate), levels=1, scheme="seed")
    assert r.status in (carpus.Status.Success, carpus.Status.NoConvergence)
    assert r.levels[-1].level == 1 and r.final.rms_mm < 0.5


def test_register_recovers_a_known_motion(lunate, lunate_fit):
    R = rotation([0.3, -0.5, 0.8], 12.0)
    t = np.array([1.5, -2.0, 0.7])
    moved = fit.sample_ct(lunate, spacing_mm=0.4, seed=7, rotation=R, translation=t)
    r = kin.register_surface(lunate_fit.surface, moved)
    assert r.status == carpus.Status.Success, r.message
    err = kin.RigidTransform(R, t).inverse() @ r.transform
    assert math.degrees(err.rotation_angle) < 0.1
    assert np.linalg.norm(err.translation) < 0.05
    assert r.rms_mm < 0.05 and r.matrix.shape == (4, 4) and np.allclose(r.matrix, r.transform.to_matrix())
    assert 0 <= r.ambiguity <= 1 and r.distinct_solutions >= 1 and r.starts_tried >= 4
    # Precision estimate: positive, finite, small for a lunate; the axis is a unit vector.
    assert 0 < r.rotation_sigma_deg < 0.1 and 0 < r.translation_sigma_mm < 0.05
    assert np.linalg.norm(r.weakest_rotation_axis) == pytest.approx(1.0, abs=1e-9)
    assert r.as_dict()["rotation_sigma_deg"] == r.rotation_sigma_deg
    assert r.residuals.shape == (len(moved),) and r.inliers.dtype == bool
    # A given start (4 x 4 matrix), a SurfaceQuery and a RegistrationReference give the same answer.
    init = np.eye(4)
    init[:3, :3] = rotation([0.3, -0.5, 0.8], 10.0)
    init[:3, 3] = t
    query = carpus.SurfaceQuery(lunate_fit.surface)
    a = kin.register_surface(query, moved, init=init, threads=1)
    b = kin.register_surface(kin.RegistrationReference(query), moved, init=init, threads=2)
    assert a.starts_tried == 1 and a.transform.is_approx(b.transform, 1e-12, 1e-10)
    assert math.degrees((kin.RigidTransform(R, t).inverse() @ a.transform).rotation_angle) < 0.1


def test_shape_prior_changes_only_what_the_data_leave_open(lunate, lunate_points, lunate_fit):
    """shape_prior=True keeps the generator's curvature where data are missing; on a complete scan the fit
    to the data stays as close (RMS within 10%) while the surface differs from the default fit."""
    G = fit.phantom_generator(lunate)
    r = fit.fit_surface(lunate_points, G, shape_prior=True)
    assert r.status != carpus.Status.NumericalIssue, r.message
    assert r.final.rms_mm < 1.1 * lunate_fit.final.rms_mm + 1e-4
    V0 = lunate_fit.surface.tessellate(4)[0]
    V1 = r.surface.tessellate(4)[0]
    assert V0.shape == V1.shape and np.abs(V1 - V0).max() > 1e-4


def test_level3_iterations_caps_level_3(lunate):
    """level3_iterations=1 (the dense preset's setting): level 3 takes one step and ends as converged, where
    it would otherwise go on (CT contours, two refinement steps)."""
    G = fit.phantom_generator(lunate)
    P = fit.sample_ct(lunate, spacing_mm=0.1, noise_mm=0.02, seed=3)
    one = fit.fit_surface(P, G, refinement=2, level3_iterations=1)
    assert one.status == carpus.Status.Success, one.message
    assert one.levels[-1].level == 3 and one.levels[-1].iterations == 1 and one.levels[-1].patches_fitted > 0
    assert one.levels[-1].rms_mm < one.levels[-2].rms_mm
    more = fit.fit_surface(P, G, refinement=2)
    assert more.levels[-1].iterations > 1
    with pytest.raises(carpus.InvalidInput, match=r"^fit: level3Iterations must be >= 0, got -1$"):
        fit.fit_surface(P, G, level3_iterations=-1)


def test_gross_outliers_are_left_out(lunate):
    """A stray point a metre off the bone is left out of the levels (gross_outliers) but counted in final;
    gross_outlier_factor=0 fits every point; a coordinate beyond 1e150 mm is an error naming the row."""
    G = fit.phantom_generator(lunate)
    P = fit.sample_ct(lunate, spacing_mm=0.5, noise_mm=0.02, seed=3)
    n = P.shape[0]
    D = np.vstack([P, [[1000.0, 0.0, 0.0]]])
    r = fit.fit_surface(D, G, levels=2)
    assert r.gross_outliers == [n]
    assert r.as_dict()["gross_outliers"] == 1 and r.as_dict()["gross_outlier_points"] == [n]
    assert any("gross outliers" in w for w in r.warnings)
    assert r.distances.shape == (n + 1,) and r.distances[n] > 980
    assert r.final.max_mm == pytest.approx(r.distances.max())
    assert r.final.iterations == sum(l.iterations for l in r.levels[1:])
    clean = fit.fit_surface(P, G, levels=2)
    assert r.distances[:n].mean() < 1.2 * clean.distances.mean()
    assert fit.fit_surface(D, G, levels=1, gross_outlier_factor=0).gross_outliers == []
    with pytest.raises(carpus.InvalidInput, match=r"^fit: grossOutlierFactor must be a finite factor >= 0, got -2$"):
        fit.fit_surface(P, G, gross_outlier_factor=-2)
    D[n, 0] = 1e155
    with pytest.raises(carpus.InvalidInput, match=rf"^fit: data point {n} has a coordinate of magnitude 1e\+155 mm, beyond 1e150 mm"):
        fit.fit_surface(D, G)


def test_errors_carry_the_cpp_message(lunate, lunate_fit):
    with pytest.raises(carpus.InvalidInput, match=r"unknown phantom shape 'femur'; known shapes: scaphoid, lunate"):
        fit.make_shape("femur")
    G = fit.phantom_generator(lunate)
    with pytest.raises(carpus.InvalidInput, match=r"^fit: 0 data points; a fit needs at least 20$"):
        fit.fit_surface(np.empty((0, 3)), G)
    P = fit.sample_ct(lunate, spacing_mm=0.5)
    P[5, 1] = np.nan
    with pytest.raises(carpus.InvalidInput, match=r"^fit: data point 5 has a non-finite coordinate$"):
        fit.fit_surface(P, G)
    with pytest.raises(carpus.InvalidInput, match="levels must be 1, 2 or 3, got 4"):
        fit.fit_surface(np.nan_to_num(P), G, levels=4)
    with pytest.raises(carpus.InvalidInput, match="fit scheme must be 'robust' or 'seed'"):
        fit.fit_surface(P, G, scheme="magic")
    with pytest.raises(carpus.InvalidInput, match=r"points: expected an \(n, 3\) array"):
        fit.fit_surface(np.zeros((30, 2)), G)
    with pytest.raises(carpus.InvalidInput):
        fit.sample_ct(lunate, slice_mm=-1)
    with pytest.raises(carpus.InvalidInput, match=r"^registration: needs at least 6 points \(6 degrees of freedom\), got 3$"):
        kin.register_surface(lunate_fit.surface, np.zeros((3, 3)))


def test_open_end_follows_the_data_boundary():
    """An open generator's boundary ends at the data's own boundary: the phantom radius's truth mesh (cut
    at z = cut_height) fitted with its rim (Mesh.boundary_vertices) as data_boundary ends at the cut;
    without boundary rows the fitted open end runs on beyond it."""
    radius = fit.make_shape("radius")
    truth = radius.truth_mesh(1.0)
    rim = truth.boundary_vertices()
    assert len(rim) > 50 and np.allclose(truth.vertices[rim, 2], radius.cut_height)
    assert carpus.Mesh(truth.vertices[:3], [[0, 1, 2]]).boundary_vertices() == [0, 1, 2]
    G = fit.phantom_generator(radius)
    beyond = {}
    for name, options in {"off": dict(boundary_weight=0), "rim": dict(data_boundary=truth.vertices[rim])}.items():
        r = fit.fit_surface(truth.vertices, G, levels=2, **options)
        assert r.status != carpus.Status.NumericalIssue, r.message
        V = r.surface.tessellate(4)[0]
        beyond[name] = radius.cut_height - V[:, 2].min()
    print("fitted open end beyond the cut: %.3f mm without boundary rows, %.3f mm with the rim" % (beyond["off"], beyond["rim"]))
    assert abs(beyond["rim"]) < 0.05
    assert beyond["off"] > 2 * abs(beyond["rim"]) + 0.1
    with pytest.raises(carpus.InvalidInput, match=r"^fit: data boundary point 1 has a non-finite coordinate$"):
        fit.fit_surface(truth.vertices, G, data_boundary=[[0, 0, 0], [0, math.nan, 0]])


def test_retain_freed_memory_is_accepted_on_glibc():
    """The allocator tuning of the carpus tool (allocator.h): glibc accepts both thresholds."""
    import platform
    expected = platform.libc_ver()[0] == "glibc"
    assert fit.retain_freed_memory() is expected
