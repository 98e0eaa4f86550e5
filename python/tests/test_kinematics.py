"""carpus.kinematics through the bindings: rigid transforms, helical axis of a known screw, Cardan and
wrist angles, inertial properties of a box, pose series files (JSON, CSV, Motion)."""
import math
import pickle

import numpy as np
import pytest

import carpus
from carpus import kinematics as kin
from carpus.kinematics import RigidTransform


def rodrigues(axis, angle):
    n = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -n[2], n[1]], [n[2], 0, -n[0]], [-n[1], n[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


def random_rigid(rng):
    R = rodrigues(rng.normal(size=3), rng.uniform(0.1, 3.0))
    return RigidTransform(R, rng.normal(size=3) * 10)


def test_rigid_transform_matrix_compose_inverse_apply():
    rng = np.random.default_rng(1)
    a, b = random_rigid(rng), random_rigid(rng)
    A, B = a.to_matrix(), b.to_matrix()
    assert A.shape == (4, 4) and np.array_equal(A[3], [0, 0, 0, 1])
    assert np.allclose((a @ b).to_matrix(), A @ B, atol=1e-13)
    assert np.allclose(a.compose(B).matrix, A @ B, atol=1e-13)
    assert (a.inverse() @ a).is_approx(RigidTransform.identity(), 1e-14, 1e-13)
    assert RigidTransform.from_matrix(A).is_approx(a, 0, 0)
    P = rng.normal(size=(20, 3))
    assert np.allclose(a.apply(P), P @ A[:3, :3].T + A[:3, 3], atol=1e-13)
    assert np.allclose(a.apply(P[0]), A[:3, :3] @ P[0] + A[:3, 3], atol=1e-13)
    assert np.allclose(a.apply_to_vector(P), P @ A[:3, :3].T, atol=1e-13)
    angle, axis = kin.rotation_angle_axis(a)
    assert a.rotation_angle == pytest.approx(angle) and np.allclose(a.rotation_axis, axis)
    assert np.allclose(kin.rotation_from_angle_axis(axis, angle), a.rotation, atol=1e-13)
    omega, v = kin.log_rigid(a)
    assert kin.exp_twist(omega, v).is_approx(a, 1e-12, 1e-11)
    assert kin.sclerp(a, b, 0.0).is_approx(a, 1e-12, 1e-11) and kin.sclerp(a, b, 1.0).is_approx(b, 1e-12, 1e-11)
    assert pickle.loads(pickle.dumps(a)).is_approx(a, 0, 0)


def test_rigid_transform_validation():
    M = np.eye(4)
    M[0, 0] = 1.1
    with pytest.raises(carpus.InvalidInput, match="pose 7"):
        RigidTransform.from_matrix(M, context="pose 7")
    with pytest.raises(carpus.InvalidInput, match=r"expected a \(4, 4\) matrix"):
        RigidTransform.from_matrix(np.eye(3))
    with pytest.raises(carpus.InvalidInput):
        kin.helical_axis(np.full((4, 4), np.nan))
    fixed = kin.project_to_rigid(M)
    assert np.allclose(fixed.rotation @ fixed.rotation.T, np.eye(3), atol=1e-14)
    assert np.allclose(kin.nearest_rotation(np.diag([2.0, 1.0, 1.0])), np.eye(3))


def test_helical_axis_of_a_known_screw():
    n = np.array([1.0, 1.0, 0.0]) / math.sqrt(2)
    q = np.array([5.0, -3.0, 2.0])
    angle, slide = math.radians(60), 4.0
    # T x = R (x - q) + q + slide n, built here with numpy.
    R = rodrigues(n, angle)
    M = np.eye(4)
    M[:3, :3] = R
    M[:3, 3] = q - R @ q + slide * n
    h = kin.helical_axis(M)
    assert h.angle == pytest.approx(angle, abs=1e-14) and h.angle_degrees == pytest.approx(60, abs=1e-12)
    assert np.allclose(h.axis, n, atol=1e-14)
    assert h.translation == pytest.approx(slide, abs=1e-13)
    assert h.axis_defined
    assert np.allclose(h.point, q - (q @ n) * n, atol=1e-12)  # least-norm point of the axis line
    assert h.motion().is_approx(RigidTransform.from_matrix(M), 1e-13, 1e-12)
    same = kin.screw_motion(n, q, angle, slide)
    assert np.allclose(same.to_matrix(), M, atol=1e-13)
    assert kin.screw_motion(h).is_approx(same, 1e-13, 1e-12)
    assert np.allclose(kin.axis_point_near(h, q + 3 * n), q + 3 * n, atol=1e-12)
    d = h.as_dict()
    assert d["axis_defined"] and d["translation"] == h.translation
    # Small rotations: the location is reported as undefined.
    small = kin.helical_axis(kin.screw_motion(n, q, math.radians(1), slide))
    assert not small.axis_defined and np.array_equal(small.point, np.zeros(3))
    assert kin.helical_axis(kin.screw_motion(n, q, math.radians(1), slide), min_angle_degrees=0.5).axis_defined


@pytest.mark.parametrize("order", kin.all_axis_sequences())
def test_cardan_round_trip(order):
    angles = np.array([0.4, -0.3, 1.1]) if order[0] != order[2] else np.array([0.4, 0.9, -1.1])
    R = kin.compose_rotation(order, angles)
    axes = ["xyz".index(c) for c in order]
    expected = kin.elementary_rotation(axes[0], angles[0]) @ kin.elementary_rotation(axes[1], angles[1]) @ \
        kin.elementary_rotation(order[2], angles[2])
    assert np.allclose(R, expected, atol=1e-15)
    c = kin.decompose_rotation(R, order)
    assert np.allclose(c.angles, angles, atol=1e-12) and not c.gimbal_lock
    assert np.allclose(c.degrees, np.degrees(angles))


def test_wrist_angles_zxy():
    f, d, a = np.radians([20.0, 10.0, 5.0])
    R = rodrigues([0, 0, 1], f) @ rodrigues([1, 0, 0], d) @ rodrigues([0, 1, 0], a)
    w = kin.wrist_angles(R)
    assert np.allclose(w.degrees(), [20, 10, 5], atol=1e-12) and not w.gimbal_lock
    left = kin.wrist_angles(R, side="left")
    assert np.allclose(left.degrees(), [20, -10, -5], atol=1e-12)
    # From poses and frames: distal rotated by R relative to the radius; identical frames.
    distal = RigidTransform(R, [1.0, 2.0, 3.0])
    frame = RigidTransform.identity()
    assert np.allclose(kin.wrist_angles(RigidTransform(), distal, frame, frame).degrees(), [20, 10, 5], atol=1e-12)
    assert np.allclose(kin.joint_rotation(RigidTransform(), distal, frame, frame), R, atol=1e-15)
    with pytest.raises(carpus.InvalidInput, match="wrist side"):
        kin.wrist_angles(R, side="middle")


def box_mesh(a, b, c):
    V = np.array([[0, 0, 0], [0, 0, 1], [0, 1, 1], [0, 1, 0], [1, 0, 0], [1, 1, 0], [1, 1, 1], [1, 0, 1]], float)
    F = [[0, 1, 2, 3], [4, 5, 6, 7], [0, 4, 7, 1], [3, 2, 6, 5], [0, 3, 5, 4], [1, 7, 6, 2]]
    return V * [a, b, c] + [1.0, -2.0, 3.0], F


def test_inertial_properties_of_a_box():
    a, b, c = 6.0, 4.0, 2.0
    V, F = box_mesh(a, b, c)
    p = kin.inertial_properties(V, F)
    vol = a * b * c
    assert p.volume == pytest.approx(vol, rel=1e-14)
    assert np.allclose(p.centroid, [1 + a / 2, -2 + b / 2, 3 + c / 2], atol=1e-13)
    expected = vol / 12 * np.array([b * b + c * c, a * a + c * c, a * a + b * b])  # about x, y, z
    assert np.allclose(np.diag(p.inertia), expected, rtol=1e-13)
    assert np.allclose(p.principal_moments, np.sort(expected), rtol=1e-13)
    assert np.allclose(np.abs(p.axes), np.eye(3), atol=1e-12)  # e1 along x (longest), e3 along z
    assert np.linalg.det(p.axes) == pytest.approx(1.0)
    assert np.allclose(p.frame.translation, p.centroid)
    assert kin.inertial_properties(carpus.Mesh(V, F)).volume == pytest.approx(vol)
    with pytest.raises(carpus.InvalidInput, match="box"):
        kin.inertial_properties(V, F[:-1], context="box")  # open
    with pytest.raises(carpus.InvalidInput):
        kin.inertial_properties(V, [f[::-1] for f in F])  # inverted


def test_frame_from_landmarks():
    T = kin.frame_from_landmarks([1, 1, 1], [3, 1, 1], [2, 5, 1], primary_axis="x", secondary_axis="y")
    assert np.allclose(T.rotation, np.eye(3), atol=1e-15) and np.allclose(T.translation, [1, 1, 1])
    with pytest.raises(carpus.InvalidInput, match="collinear"):
        kin.frame_from_landmarks([0, 0, 0], [1, 0, 0], [2, 0, 0])


def make_series(rng):
    series = kin.PoseSeries("neutral")
    for position in ("p1", "p2"):
        for bone in kin.motion_file_bones():
            series.set_pose(bone, position, random_rigid(rng))
    return series


def test_pose_series_files_round_trip(tmp_path):
    series = make_series(np.random.default_rng(3))
    assert len(series) == 30 and series.position_names == ["p1", "p2"] and series.reference_position == "neutral"
    assert series.pose("lun", "neutral").is_approx(RigidTransform.identity(), 0, 0)

    kin.write_poses_json(tmp_path / "poses.json", series)
    kin.write_poses_csv(tmp_path / "poses.csv", series)
    kin.write_motion_file(tmp_path / "Motion01.dat", series, "p2")
    json_series = kin.read_poses_json(tmp_path / "poses.json")
    csv_series = kin.read_poses_csv(tmp_path / "poses.csv")
    motion = kin.read_motion_file(tmp_path / "Motion01.dat")
    from_motion = kin.PoseSeries("neutral")
    kin.add_motion_file(from_motion, tmp_path / "Motion01.dat", "p2")
    for bone, T in zip(kin.motion_file_bones(), motion):
        assert T.is_approx(series.pose(bone, "p2"), 0, 0)  # shortest round-trip decimals: exact
        assert from_motion.pose(bone, "p2").is_approx(T, 0, 0)
    for other in (json_series, csv_series):
        assert other.bone_names == series.bone_names and other.reference_position == "neutral"
        for bone in series.bone_names:
            for position in series.position_names:
                assert other.pose(bone, position).is_approx(series.pose(bone, position), 0, 0)
    assert kin.parse_poses_json(series.to_json()).pose("cap", "p1").is_approx(series.pose("cap", "p1"), 0, 0)
    assert len(kin.parse_poses_csv(series.to_csv())) == 30
    assert len(kin.parse_motion_file(series.motion_file_text("p1"))) == 15
    rel = series.relative_pose("cap", "rad", "p1")
    assert rel.is_approx(series.pose("rad", "p1").inverse() @ series.pose("cap", "p1"), 1e-14, 1e-12)


def test_pose_errors_name_the_element(tmp_path):
    series = make_series(np.random.default_rng(4))
    with pytest.raises(carpus.InvalidInput, match="unknown bone 'xyz'"):
        series.pose("xyz", "p1")
    with pytest.raises(carpus.InvalidInput, match="unknown position 'p9'"):
        series.pose("lun", "p9")
    bad = tmp_path / "Motion03.dat"
    bad.write_text("1 0 0\n0 1\n")
    with pytest.raises(carpus.InvalidInput, match="Motion03.dat: line 2"):
        kin.read_motion_file(bad)
