"""Tests of hecal.geometry.se3: validation, inversion, rotation parameterisations, averaging.

Expectations come from the math (closed-form rotations, identities) or from independent
constructions, never from earlier runs of the code under test.
"""

from __future__ import annotations

import numpy as np
import pytest

from hecal.errors import BadInputError
from hecal.geometry.se3 import (
    average_rotations,
    average_transforms,
    check_rotation,
    check_transform,
    check_transforms,
    euler_from_matrix,
    invert,
    make_transform,
    matrix_from_modified_rodrigues,
    matrix_from_quaternion,
    matrix_from_rotvec,
    modified_rodrigues_from_matrix,
    pose_vector_from_transform,
    quaternion_xyzw_from_matrix,
    rotation_angle,
    rotation_distance,
    rotvec_from_matrix,
    skew,
    transform_distance,
    transform_from_pose_vector,
)


def rot_x(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


def rot_y(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1.0, 0], [-s, 0, c]])


def rot_z(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def rodrigues(axis, angle):
    """Rotation matrix by Rodrigues' formula, written out independently of hecal."""
    n = np.asarray(axis, dtype=float)
    n = n / np.linalg.norm(n)
    k = np.array([[0, -n[2], n[1]], [n[2], 0, -n[0]], [-n[1], n[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * (k @ k)


def random_unit(rng, size=None):
    v = rng.normal(size=(3,) if size is None else (size, 3))
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def random_rotation(rng, max_angle=np.pi):
    return rodrigues(random_unit(rng), rng.uniform(0, max_angle))


def random_transform(rng):
    m = np.eye(4)
    m[:3, :3] = random_rotation(rng)
    m[:3, 3] = rng.uniform(-1, 1, size=3)
    return m


@pytest.fixture
def rng():
    return np.random.default_rng(20240611)


# --- check_transform -------------------------------------------------------------------------


def _valid(rng):
    return random_transform(rng)


def _raises_naming(m, station=7, name="gripper2base"):
    with pytest.raises(BadInputError) as info:
        check_transform(m, name, station)
    message = str(info.value)
    assert name in message
    assert f"station {station}" in message
    return message


def test_check_transform_rejects_nan_naming_the_station(rng):
    m = _valid(rng)
    m[1, 2] = np.nan
    message = _raises_naming(m)
    assert "NaN" in message


def test_check_transform_rejects_infinity(rng):
    m = _valid(rng)
    m[0, 3] = np.inf
    _raises_naming(m)


@pytest.mark.parametrize("shape", [(3, 4), (4, 3), (3, 3), (16,), (2, 4, 4)])
def test_check_transform_rejects_wrong_shape(shape):
    message = _raises_naming(np.zeros(shape))
    assert "shape" in message


def test_check_transform_rejects_non_numeric():
    with pytest.raises(BadInputError):
        check_transform([["a"] * 4] * 4, "target2cam", 3)


def test_check_transform_rejects_bad_last_row(rng):
    m = _valid(rng)
    m[3] = [0.0, 0.0, 0.1, 1.0]
    message = _raises_naming(m, station=0, name="target2cam")
    assert "last row" in message


def test_check_transform_rejects_a_transposed_matrix(rng):
    m = _valid(rng)
    m[:3, 3] = [0.3, -0.2, 0.5]
    _raises_naming(m.T, station="s12")


def test_check_transform_rejects_last_row_scaled(rng):
    m = _valid(rng)
    m[3, 3] = 2.0
    _raises_naming(m)


def test_check_transform_rejects_non_orthonormal(rng):
    m = _valid(rng)
    m[:3, :3] *= 1.01  # a scale folded into the rotation
    message = _raises_naming(m, station=4)
    assert "orthonormal" in message


def test_check_transform_rejects_sheared_rotation(rng):
    m = _valid(rng)
    m[0, 1] += 0.05
    _raises_naming(m)


def test_check_transform_rejects_reflection(rng):
    m = _valid(rng)
    m[:3, :3] = m[:3, :3] @ np.diag([1.0, 1.0, -1.0])  # orthonormal, det -1
    assert np.isclose(np.linalg.det(m[:3, :3]), -1.0)
    message = _raises_naming(m, station=2)
    assert "determinant" in message


def test_check_transform_without_station_names_the_matrix(rng):
    m = _valid(rng)
    m[2, 2] = np.nan
    with pytest.raises(BadInputError, match="cam2gripper"):
        check_transform(m, "cam2gripper")


def test_check_transform_accepts_rotation_rounded_to_5_decimals(rng):
    for _ in range(20):
        m = _valid(rng)
        rounded = np.round(m, 5)
        out = check_transform(rounded, "gripper2base", 1)
        r = out[:3, :3]
        # projected back onto SO(3) ...
        assert np.allclose(r.T @ r, np.eye(3), atol=1e-12)
        assert np.isclose(np.linalg.det(r), 1.0, atol=1e-12)
        # ... and still the rotation that was written (rounding moved entries by <= 5e-6)
        assert rotation_distance(r, m[:3, :3]) < 2e-5
        assert np.array_equal(out[:3, 3], rounded[:3, 3])
        assert np.array_equal(out[3], [0.0, 0.0, 0.0, 1.0])


def test_check_transform_returns_valid_input_unchanged(rng):
    m = _valid(rng)
    out = check_transform(m.tolist())
    assert out.shape == (4, 4) and out.dtype == float
    assert np.allclose(out, m, atol=1e-14)


def test_check_transforms_names_the_failing_station_index(rng):
    stack = np.stack([_valid(rng) for _ in range(5)])
    stack[3, 0, 0] = np.nan
    with pytest.raises(BadInputError, match="station 3"):
        check_transforms(stack, "target2cam")


def test_check_transforms_rejects_wrong_stack_shape():
    with pytest.raises(BadInputError):
        check_transforms(np.zeros((4, 4)), "gripper2base")
    with pytest.raises(BadInputError):
        check_transforms(np.zeros((3, 3, 3)), "gripper2base")


def test_check_rotation(rng):
    r = random_rotation(rng)
    assert np.allclose(check_rotation(r), r, atol=1e-14)
    with pytest.raises(BadInputError):
        check_rotation(-r)  # det -1
    with pytest.raises(BadInputError):
        check_rotation(np.eye(4))
    bad = r.copy()
    bad[0, 0] = np.nan
    with pytest.raises(BadInputError, match="station 5"):
        check_rotation(bad, "R", 5)


# --- building, inverting, composing ----------------------------------------------------------


def test_make_transform_maps_points(rng):
    r = random_rotation(rng)
    t = rng.normal(size=3)
    a2b = make_transform(r, t)
    p_in_a = rng.normal(size=3)
    p_in_b = a2b @ np.append(p_in_a, 1.0)
    assert np.allclose(p_in_b[:3], r @ p_in_a + t)
    assert p_in_b[3] == 1.0


def test_make_transform_broadcasts():
    rs = np.stack([rot_z(a) for a in (0.1, 0.2, 0.3)])
    out = make_transform(rs, np.zeros(3))
    assert out.shape == (3, 4, 4)
    assert np.allclose(out[:, :3, :3], rs)
    assert np.allclose(out[:, 3], [0, 0, 0, 1])


def test_invert_identities(rng):
    for _ in range(20):
        a2b = random_transform(rng)
        b2c = random_transform(rng)
        b2a = invert(a2b)
        assert np.allclose(b2a @ a2b, np.eye(4), atol=1e-12)
        assert np.allclose(a2b @ b2a, np.eye(4), atol=1e-12)
        assert np.allclose(invert(b2a), a2b, atol=1e-12)
        assert np.allclose(b2a, np.linalg.inv(a2b), atol=1e-12)
        # inv(b2c @ a2b) = inv(a2b) @ inv(b2c)
        assert np.allclose(invert(b2c @ a2b), b2a @ invert(b2c), atol=1e-12)


def test_invert_is_batched(rng):
    stack = np.stack([random_transform(rng) for _ in range(6)])
    inv = invert(stack)
    assert inv.shape == (6, 4, 4)
    assert np.allclose(inv @ stack, np.eye(4), atol=1e-12)


def test_invert_maps_points_back(rng):
    a2b = random_transform(rng)
    p_in_a = np.append(rng.normal(size=3), 1.0)
    assert np.allclose(invert(a2b) @ (a2b @ p_in_a), p_in_a)


def test_skew_is_the_cross_product(rng):
    a, b = rng.normal(size=(2, 3))
    assert np.allclose(skew(a) @ b, np.cross(a, b))
    assert np.allclose(skew(a), -skew(a).T)
    batch = rng.normal(size=(5, 3))
    assert np.allclose(np.einsum("nij,nj->ni", skew(batch), b[None].repeat(5, 0)),
                       np.cross(batch, b))


# --- rotation vectors ------------------------------------------------------------------------


def test_matrix_from_rotvec_matches_elementary_rotations():
    a = 0.7
    assert np.allclose(matrix_from_rotvec([a, 0, 0]), rot_x(a))
    assert np.allclose(matrix_from_rotvec([0, a, 0]), rot_y(a))
    assert np.allclose(matrix_from_rotvec([0, 0, a]), rot_z(a))


def test_rotvec_round_trip_random(rng):
    axes = random_unit(rng, 50)
    angles = rng.uniform(0, np.pi - 1e-3, size=50)
    rv = axes * angles[:, None]
    m = matrix_from_rotvec(rv)
    assert m.shape == (50, 3, 3)
    expected = np.stack([rodrigues(n, a) for n, a in zip(axes, angles, strict=True)])
    assert np.allclose(m, expected, atol=1e-12)
    assert np.allclose(rotvec_from_matrix(m), rv, atol=1e-10)


@pytest.mark.parametrize("angle", [0.0, 1e-12, 1e-9, 1e-6, 1e-4])
def test_rotvec_near_zero(angle, rng):
    n = random_unit(rng)
    m = rodrigues(n, angle) if angle > 0 else np.eye(3)
    rv = rotvec_from_matrix(m)
    # relative accuracy, not just absolute: an arccos formula would lose all digits here
    assert np.linalg.norm(rv - angle * n) <= 1e-9 * angle + 1e-15
    assert rotation_angle(m) == pytest.approx(angle, rel=1e-6, abs=1e-15)


@pytest.mark.parametrize("delta", [0.0, 1e-9, 1e-6, 1e-3])
def test_rotvec_near_pi(delta, rng):
    n = random_unit(rng)
    angle = np.pi - delta
    m = rodrigues(n, angle)
    rv = rotvec_from_matrix(m)
    assert np.linalg.norm(rv) == pytest.approx(angle, abs=1e-8)
    assert np.linalg.norm(rv) <= np.pi + 1e-12
    # the axis is the same line (sign is arbitrary only at exactly pi)
    assert abs(abs(rv @ n) / np.linalg.norm(rv) - 1.0) < 1e-10
    if delta >= 1e-6:
        assert rv @ n > 0
    assert np.allclose(matrix_from_rotvec(rv), m, atol=1e-12)
    assert rotation_angle(m) == pytest.approx(angle, abs=1e-8)


@pytest.mark.parametrize("angle", [np.pi / 2 - 1e-9, np.pi / 2, np.pi / 2 + 1e-9, 2.0, 3.0])
def test_rotvec_is_continuous_where_the_axis_formula_changes(angle, rng):
    # below 90 deg the axis comes from the antisymmetric part, above it from the symmetric part
    n = random_unit(rng)
    rv = rotvec_from_matrix(rodrigues(n, angle))
    assert np.allclose(rv, angle * n, atol=1e-12)


def test_one_rotvec_and_a_stack_give_the_same_matrices(rng):
    rv = random_unit(rng, 5) * np.array([0.0, 1e-6, 0.3, 2.0, 3.1])[:, None]
    stacked = matrix_from_rotvec(rv)
    for one, matrix in zip(rv, stacked, strict=True):
        assert np.allclose(matrix_from_rotvec(one), matrix, atol=1e-15)
        angle = np.linalg.norm(one)
        assert np.allclose(matrix, rodrigues(one, angle) if angle > 0 else np.eye(3), atol=1e-12)


def test_rotvec_angle_wraps_into_0_pi():
    rv = np.array([0.0, 0.0, 1.5 * np.pi])  # same as -pi/2 about z
    m = matrix_from_rotvec(rv)
    assert np.allclose(m, rot_z(-np.pi / 2))
    assert np.allclose(rotvec_from_matrix(m), [0, 0, -np.pi / 2])


# --- quaternions -----------------------------------------------------------------------------


def test_quaternion_orders():
    a = 0.9
    s, c = np.sin(a / 2), np.cos(a / 2)
    xyzw = [0.0, 0.0, s, c]
    wxyz = [c, 0.0, 0.0, s]
    assert np.allclose(matrix_from_quaternion(xyzw, "xyzw"), rot_z(a))
    assert np.allclose(matrix_from_quaternion(wxyz, "wxyz"), rot_z(a))
    # the same four numbers read in the other order are a different rotation
    assert not np.allclose(matrix_from_quaternion(xyzw, "wxyz"), rot_z(a), atol=1e-3)


def test_quaternion_about_x_in_both_orders():
    a = -0.4
    s, c = np.sin(a / 2), np.cos(a / 2)
    assert np.allclose(matrix_from_quaternion([s, 0, 0, c], "xyzw"), rot_x(a))
    assert np.allclose(matrix_from_quaternion([c, s, 0, 0], "wxyz"), rot_x(a))


def test_quaternion_xyzw_from_matrix_is_scalar_last_and_canonical():
    a = 0.9
    q = quaternion_xyzw_from_matrix(rot_z(a))
    assert np.allclose(q, [0, 0, np.sin(a / 2), np.cos(a / 2)])
    # the scalar part is made >= 0 (q and -q are the same rotation)
    q2 = quaternion_xyzw_from_matrix(rodrigues([0, -1, 0], 3.0))
    assert q2[3] >= 0
    assert np.isclose(np.linalg.norm(q2), 1.0)
    assert np.allclose(matrix_from_quaternion(q2, "xyzw"), rodrigues([0, -1, 0], 3.0))


def test_quaternion_round_trip_batched(rng):
    rs = np.stack([random_rotation(rng) for _ in range(10)])
    q = quaternion_xyzw_from_matrix(rs)
    assert q.shape == (10, 4)
    assert np.all(q[:, 3] >= 0)
    assert np.allclose(matrix_from_quaternion(q, "xyzw"), rs, atol=1e-12)
    assert np.allclose(matrix_from_quaternion(q[:, [3, 0, 1, 2]], "wxyz"), rs, atol=1e-12)


@pytest.mark.parametrize("q", [[0.0, 0.0, 0.0, 2.0], [0.1, 0.2, 0.3, 0.4], [0, 0, 0, 0],
                               [np.nan, 0, 0, 1]])
def test_non_unit_quaternion_is_rejected(q):
    with pytest.raises(BadInputError):
        matrix_from_quaternion(q, "xyzw")
    with pytest.raises(BadInputError):
        matrix_from_quaternion(q, "wxyz")


def test_quaternion_order_is_required_and_checked():
    with pytest.raises(BadInputError):
        matrix_from_quaternion([0, 0, 0, 1], "wzyx")
    with pytest.raises(TypeError):
        matrix_from_quaternion([0, 0, 0, 1])  # no default order on purpose


# --- Tsai & Lenz's modified Rodrigues vector (eqs. 9, 10) ------------------------------------


def test_modified_rodrigues_norm_and_direction(rng):
    for angle in [1e-8, 0.01, 0.5, 1.0, 2.0, 3.0, np.pi - 1e-6]:
        n = random_unit(rng)
        p_r = modified_rodrigues_from_matrix(rodrigues(n, angle))
        assert np.linalg.norm(p_r) == pytest.approx(2 * np.sin(angle / 2), rel=1e-7, abs=1e-15)
        assert np.allclose(p_r, 2 * np.sin(angle / 2) * n, atol=1e-8)


def test_modified_rodrigues_of_identity_is_zero():
    assert np.allclose(modified_rodrigues_from_matrix(np.eye(3)), 0.0)
    assert np.allclose(matrix_from_modified_rodrigues(np.zeros(3)), np.eye(3))


def test_modified_rodrigues_eq10_inverse_round_trip(rng):
    rs = np.stack([random_rotation(rng) for _ in range(30)])
    p_r = modified_rodrigues_from_matrix(rs)
    assert p_r.shape == (30, 3)
    assert np.allclose(matrix_from_modified_rodrigues(p_r), rs, atol=1e-10)


def test_modified_rodrigues_eq10_against_rodrigues_formula(rng):
    for angle in [0.2, 1.3, 2.9, np.pi]:
        n = random_unit(rng)
        p_r = 2 * np.sin(angle / 2) * n
        assert np.allclose(matrix_from_modified_rodrigues(p_r), rodrigues(n, angle), atol=1e-12)


# --- pose vectors ----------------------------------------------------------------------------


def test_pose_vector_known_value():
    pose = [0.1, -0.2, 0.3, 0.0, 0.0, np.pi / 2]
    m = transform_from_pose_vector(pose)
    assert np.allclose(m[:3, 3], [0.1, -0.2, 0.3])
    assert np.allclose(m[:3, :3], rot_z(np.pi / 2))
    assert np.allclose(m[3], [0, 0, 0, 1])


def test_pose_vector_round_trip(rng):
    rv = random_unit(rng, 20) * rng.uniform(0, 3.1, size=(20, 1))
    pose = np.concatenate([rng.uniform(-1, 1, size=(20, 3)), rv], axis=1)
    m = transform_from_pose_vector(pose)
    assert m.shape == (20, 4, 4)
    assert np.allclose(pose_vector_from_transform(m), pose, atol=1e-10)
    single = random_transform(rng)
    assert np.allclose(transform_from_pose_vector(pose_vector_from_transform(single)), single,
                       atol=1e-12)


def test_euler_from_matrix_extrinsic_xyz():
    angles = np.array([0.3, -0.5, 1.1])
    # extrinsic x, then y, then z: R = Rz Ry Rx
    r = rot_z(angles[2]) @ rot_y(angles[1]) @ rot_x(angles[0])
    assert np.allclose(euler_from_matrix(r, "xyz"), angles)


# --- distances -------------------------------------------------------------------------------


def test_transform_distance_known_values():
    a = make_transform(rot_z(0.2), [1.0, 2.0, 3.0])
    b = make_transform(rot_z(0.5), [1.0, 2.0 + 3.0, 3.0 + 4.0])
    rot, trans = transform_distance(a, b)
    assert rot == pytest.approx(0.3, abs=1e-12)
    assert trans == pytest.approx(5.0, abs=1e-12)
    rot_ba, trans_ba = transform_distance(b, a)
    assert rot_ba == pytest.approx(rot) and trans_ba == pytest.approx(trans)


def test_transform_distance_of_equal_transforms_is_zero(rng):
    a = random_transform(rng)
    rot, trans = transform_distance(a, a.copy())
    assert rot < 1e-12 and trans == 0.0


def test_transform_distance_is_batched_and_geodesic(rng):
    base = random_transform(rng)
    angles = np.array([0.0, 1e-7, 0.4, 2.0, np.pi])
    axes = random_unit(rng, len(angles))
    moved = np.stack([
        make_transform(base[:3, :3] @ rodrigues(n, a), base[:3, 3] + [0, 0, a])
        for n, a in zip(axes, angles, strict=True)
    ])
    rot, trans = transform_distance(base[None], moved)
    assert rot.shape == (5,) and trans.shape == (5,)
    assert np.allclose(rot, angles, atol=1e-8)
    assert np.allclose(trans, angles, atol=1e-12)


def test_rotation_distance_is_left_and_right_invariant(rng):
    ra, rb, q = (random_rotation(rng) for _ in range(3))
    d = rotation_distance(ra, rb)
    assert rotation_distance(q @ ra, q @ rb) == pytest.approx(d, abs=1e-10)
    assert rotation_distance(ra @ q, rb @ q) == pytest.approx(d, abs=1e-10)


# --- averaging -------------------------------------------------------------------------------


def test_average_of_symmetric_perturbations_is_the_centre(rng):
    centre = random_rotation(rng)
    omegas = random_unit(rng, 6) * rng.uniform(0.05, 0.6, size=(6, 1))
    rotations = np.concatenate([
        centre @ matrix_from_rotvec(omegas),
        centre @ matrix_from_rotvec(-omegas),
    ])
    mean = average_rotations(rotations)
    assert rotation_distance(mean, centre) < 1e-12


def test_average_of_identical_rotations_is_that_rotation(rng):
    r = random_rotation(rng)
    mean = average_rotations(np.stack([r] * 7))
    assert np.allclose(mean, r, atol=1e-12)


def test_average_is_geodesic_not_chordal():
    # Rotations about one axis: the geodesic (Karcher) mean is the mean angle (0.8 rad here);
    # the chordal (quaternion eigenvector) mean of these three is a different angle.
    angles = np.array([0.0, 0.0, 2.4])
    mean = average_rotations(np.stack([rot_z(a) for a in angles]))
    assert rotation_distance(mean, rot_z(angles.mean())) < 1e-10


def test_weighted_average_about_one_axis():
    mean = average_rotations(np.stack([rot_z(0.0), rot_z(1.2)]), weights=[3.0, 1.0])
    assert rotation_distance(mean, rot_z(0.3)) < 1e-10


def test_average_transforms(rng):
    centre = random_rotation(rng)
    omegas = random_unit(rng, 4) * 0.3
    rotations = np.concatenate([centre @ matrix_from_rotvec(omegas),
                                centre @ matrix_from_rotvec(-omegas)])
    translations = rng.normal(size=(8, 3))
    mean = average_transforms(make_transform(rotations, translations))
    assert rotation_distance(mean[:3, :3], centre) < 1e-12
    assert np.allclose(mean[:3, 3], translations.mean(axis=0))
    assert np.allclose(mean[3], [0, 0, 0, 1])
