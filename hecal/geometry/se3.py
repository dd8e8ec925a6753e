"""Rigid transforms in SE(3): validation, inversion, rotation parameterisations, averaging.

Conventions (docs/conventions.md): a transform is a ``(4, 4)`` float array named ``src2dst`` that maps
points from frame ``src`` into frame ``dst``: ``p_in_dst = src2dst @ p_in_src``. Stacks of
transforms are ``(N, 4, 4)``. Translations are metres, angles radians.

Rotation parameterisations:

* rotation vector ``rotvec`` (axis * angle, rad): the UR TCP-pose and OpenCV ``solvePnP`` form;
* quaternions, always with the component order in the name: ``xyzw`` (scipy, ROS) or ``wxyz``;
* Tsai & Lenz's modified Rodrigues vector ``P_r = 2 sin(theta/2) n`` (Tsai & Lenz 1989, eq. 9),
  with the inverse map of eq. (10);
* Euler angles only at the edges (files and reports), through :func:`euler_from_matrix`.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

from hecal.errors import BadInputError

#: Largest |R^T R - I| entry accepted as "orthonormal up to rounding" in user input.
ORTHONORMAL_TOLERANCE = 1e-3


def _where(name: str, station) -> str:
    return f"{name} of station {station}" if station is not None else name


def check_transform(a2b, name: str = "transform", station=None) -> np.ndarray:
    """Validate one homogeneous transform and return it as a clean ``(4, 4)`` float array.

    Checks: shape ``(4, 4)``, all entries finite, last row ``[0, 0, 0, 1]``, rotation block
    orthonormal within :data:`ORTHONORMAL_TOLERANCE` and with determinant +1. A rotation within
    tolerance is projected onto the nearest rotation (SVD), so files written with few decimals
    are accepted. Errors are :class:`BadInputError` naming ``name`` and ``station``.
    """
    where = _where(name, station)
    try:
        m = np.array(a2b, dtype=float)
    except (TypeError, ValueError) as exc:
        raise BadInputError(f"{where} is not a numeric 4x4 matrix: {exc}") from None
    if m.shape != (4, 4):
        raise BadInputError(f"{where} has shape {m.shape}, expected a 4x4 homogeneous matrix")
    if not np.all(np.isfinite(m)):
        raise BadInputError(f"{where} contains NaN or infinite values: re-record that station")
    if not np.allclose(m[3], [0.0, 0.0, 0.0, 1.0], atol=1e-9):
        raise BadInputError(
            f"{where} has last row {m[3].tolist()}, expected [0, 0, 0, 1]: is it transposed?"
        )
    m[:3, :3] = _checked_rotation(m[:3, :3], where)
    m[3] = (0.0, 0.0, 0.0, 1.0)
    return m


def check_rotation(rotation, name: str = "rotation", station=None) -> np.ndarray:
    """Validate a ``(3, 3)`` rotation matrix (finite, orthonormal, det +1) and return it."""
    where = _where(name, station)
    r = np.array(rotation, dtype=float)
    if r.shape != (3, 3):
        raise BadInputError(f"{where} has shape {r.shape}, expected a 3x3 rotation matrix")
    if not np.all(np.isfinite(r)):
        raise BadInputError(f"{where} contains NaN or infinite values")
    return _checked_rotation(r, where)


def _checked_rotation(r: np.ndarray, where: str) -> np.ndarray:
    err = np.max(np.abs(r.T @ r - np.eye(3)))
    if err > ORTHONORMAL_TOLERANCE:
        raise BadInputError(
            f"{where} has a rotation block that is not orthonormal (|R^T R - I| = {err:.2g}): "
            "check the matrix layout (row-major 4x4) and that no scale is folded into it"
        )
    if np.linalg.det(r) < 0:
        raise BadInputError(
            f"{where} has a rotation block with determinant -1 (a reflection): "
            "check the handedness of the frames"
        )
    u, _, vt = np.linalg.svd(r)
    return u @ vt


def check_transforms(stack, name: str = "transforms") -> np.ndarray:
    """Validate a stack of transforms, ``(N, 4, 4)``; errors name the failing station index."""
    try:
        arr = np.array(stack, dtype=float)
    except (TypeError, ValueError) as exc:
        raise BadInputError(f"{name} is not a numeric array of 4x4 matrices: {exc}") from None
    if arr.ndim != 3 or arr.shape[1:] != (4, 4):
        raise BadInputError(f"{name} has shape {arr.shape}, expected (N, 4, 4)")
    if len(arr) == 0:
        return arr
    rot = arr[:, :3, :3]
    with np.errstate(invalid="ignore"):
        ortho = np.max(np.abs(np.swapaxes(rot, 1, 2) @ rot - np.eye(3)), axis=(1, 2))
        bad = (
            ~np.all(np.isfinite(arr), axis=(1, 2))
            | ~np.all(np.abs(arr[:, 3] - (0.0, 0.0, 0.0, 1.0)) <= 1e-9, axis=1)
            | ~(ortho <= ORTHONORMAL_TOLERANCE)
            | ~(np.linalg.det(np.nan_to_num(rot)) > 0)
        )
    if np.any(bad):
        first = int(np.argmax(bad))
        check_transform(arr[first], name, first)  # raises with the precise reason
    u, _, vt = np.linalg.svd(rot)
    out = arr.copy()
    out[:, :3, :3] = u @ vt
    out[:, 3] = (0.0, 0.0, 0.0, 1.0)
    return out


def make_transform(rotation, translation) -> np.ndarray:
    """Build ``(..., 4, 4)`` transforms from ``(..., 3, 3)`` rotations and ``(..., 3)`` translations (m)."""
    rotation = np.asarray(rotation, dtype=float)
    translation = np.asarray(translation, dtype=float)
    shape = np.broadcast_shapes(rotation.shape[:-2], translation.shape[:-1])
    out = np.zeros(shape + (4, 4))
    out[..., :3, :3] = rotation
    out[..., :3, 3] = translation
    out[..., 3, 3] = 1.0
    return out


def invert(a2b: np.ndarray) -> np.ndarray:
    """Inverse of rigid transform(s) ``(..., 4, 4)``: ``a2b -> b2a``, using ``R^T`` (no LU)."""
    a2b = np.asarray(a2b, dtype=float)
    rt = np.swapaxes(a2b[..., :3, :3], -1, -2)
    return make_transform(rt, -np.einsum("...ij,...j->...i", rt, a2b[..., :3, 3]))


def perturbed(a2b, delta) -> np.ndarray:
    """``a2b`` (4, 4) moved by ``delta`` (6,): rotation ``R Exp(delta[:3])`` (rad, in the ``a`` frame),
    translation ``t + delta[3:]`` (m, in the ``b`` frame); the parametrisation of the solvers'
    perturbations (:func:`hecal.calibration.solvers.ml.parameter_jacobian`)."""
    out = np.array(a2b, dtype=float)
    out[:3, :3] = out[:3, :3] @ matrix_from_rotvec(np.asarray(delta[:3], dtype=float))
    out[:3, 3] = out[:3, 3] + np.asarray(delta[3:], dtype=float)
    return out


def skew(v) -> np.ndarray:
    """Skew-symmetric cross-product matrix(es) ``(..., 3, 3)`` of vector(s) ``(..., 3)``: ``skew(a) @ b = a x b``."""
    v = np.asarray(v, dtype=float)
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


def rotvec_from_matrix(rotation) -> np.ndarray:
    """Rotation vector(s) (axis * angle, rad, angle in [0, pi]) of rotation matrices ``(..., 3, 3)``.

    The log map of ``R = cos(t) I + sin(t) [a]x + (1 - cos(t)) a a^T`` in plain numpy: the solvers
    call it thousands of times per solve on a few matrices each, where scipy's ``Rotation`` spends
    about 0.5 ms a call in dispatch. Below 90 deg the axis comes from the antisymmetric part
    ``sin(t) a``, above it from the symmetric part ``(1 - cos(t)) a a^T``: each is accurate to
    rounding in its range (near 0 and near pi alike)."""
    rotation = np.asarray(rotation, dtype=float)
    r = rotation.reshape(-1, 3, 3)
    sin_axis = np.empty((len(r), 3))
    sin_axis[:, 0] = r[:, 2, 1] - r[:, 1, 2]
    sin_axis[:, 1] = r[:, 0, 2] - r[:, 2, 0]
    sin_axis[:, 2] = r[:, 1, 0] - r[:, 0, 1]
    sin_axis *= 0.5
    sine = np.sqrt((sin_axis * sin_axis).sum(axis=1))
    cosine = 0.5 * (r[:, 0, 0] + r[:, 1, 1] + r[:, 2, 2] - 1.0)
    angle = np.arctan2(sine, cosine)
    rv = sin_axis * (angle / np.where(sine > 0, sine, 1.0) + (sine == 0))[:, None]
    if (cosine < 0).any():
        wide = np.flatnonzero(cosine < 0)
        c = cosine[wide]
        outer = 0.5 * (r[wide] + np.swapaxes(r[wide], 1, 2)) - c[:, None, None] * np.eye(3)
        column = np.argmax(np.diagonal(outer, axis1=1, axis2=2), axis=1)
        picked = outer[np.arange(wide.size), :, column]
        axis = picked / np.sqrt((1.0 - c) * picked[np.arange(wide.size), column])[:, None]
        axis *= np.where((axis * sin_axis[wide]).sum(axis=1) < 0, -1.0, 1.0)[:, None]
        rv[wide] = axis * angle[wide, None]
    return rv.reshape(rotation.shape[:-2] + (3,))


def small_rotvec(rotation) -> np.ndarray:
    """First-order rotation vector(s) ``(..., 3)`` (rad) of near-identity rotations ``(..., 3, 3)``:
    the vector of their antisymmetric part (exact to second order in the angle; cheap where a
    finite difference needs many)."""
    r = np.asarray(rotation, dtype=float)
    return 0.5 * np.stack([r[..., 2, 1] - r[..., 1, 2], r[..., 0, 2] - r[..., 2, 0], r[..., 1, 0] - r[..., 0, 1]],
                          axis=-1)


def matrix_from_rotvec(rotvec) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` of rotation vectors ``(..., 3)`` (rad): Rodrigues' formula
    ``I + sin(t)/t K + (1 - cos(t))/t^2 K^2`` with ``K = [rotvec]x`` in plain numpy (see
    :func:`rotvec_from_matrix` for why not scipy), its series below 1e-4 rad (written out: ``K^2 = v v^T - t^2 I``)."""
    rotvec = np.asarray(rotvec, dtype=float)
    if rotvec.shape == (3,):
        return _matrix_from_one_rotvec(*rotvec.tolist())
    v = rotvec.reshape(-1, 3)
    x, y, z = v[:, 0], v[:, 1], v[:, 2]
    angle2 = x * x + y * y + z * z
    small = angle2 < 1e-8
    angle = np.sqrt(np.where(small, 1.0, angle2))
    a = np.where(small, 1.0 - angle2 / 6.0, np.sin(angle) / angle)
    b = np.where(small, 0.5 - angle2 / 24.0, (1.0 - np.cos(angle)) / (angle * angle))
    m = np.empty((len(v), 3, 3))
    m[:, 0, 0] = 1.0 - b * (y * y + z * z)
    m[:, 1, 1] = 1.0 - b * (x * x + z * z)
    m[:, 2, 2] = 1.0 - b * (x * x + y * y)
    bxy, bxz, byz = b * x * y, b * x * z, b * y * z
    m[:, 0, 1], m[:, 1, 0] = bxy - a * z, bxy + a * z
    m[:, 0, 2], m[:, 2, 0] = bxz + a * y, bxz - a * y
    m[:, 1, 2], m[:, 2, 1] = byz - a * x, byz + a * x
    return m.reshape(rotvec.shape[:-1] + (3, 3))


def _matrix_from_one_rotvec(x: float, y: float, z: float) -> np.ndarray:
    """:func:`matrix_from_rotvec` of one vector in scalar arithmetic (a tenth of the array path's time)."""
    angle2 = x * x + y * y + z * z
    if angle2 < 1e-8:
        a, b = 1.0 - angle2 / 6.0, 0.5 - angle2 / 24.0
    else:
        angle = math.sqrt(angle2)
        a, b = math.sin(angle) / angle, (1.0 - math.cos(angle)) / angle2
    bxy, bxz, byz = b * x * y, b * x * z, b * y * z
    return np.array([[1.0 - b * (y * y + z * z), bxy - a * z, bxz + a * y],
                     [bxy + a * z, 1.0 - b * (x * x + z * z), byz - a * x],
                     [bxz - a * y, byz + a * x, 1.0 - b * (x * x + y * y)]])


def rotation_angle(rotation) -> np.ndarray:
    """Rotation angle(s) in [0, pi] (rad) of rotation matrices ``(..., 3, 3)``, accurate near 0 and pi."""
    return np.linalg.norm(rotvec_from_matrix(rotation), axis=-1)


def quaternion_xyzw_from_matrix(rotation) -> np.ndarray:
    """Unit quaternion(s) in ``x, y, z, w`` order (scalar last, w >= 0) of ``(..., 3, 3)`` rotations."""
    rotation = np.asarray(rotation, dtype=float)
    q = Rotation.from_matrix(rotation.reshape(-1, 3, 3)).as_quat(canonical=True)
    return q.reshape(rotation.shape[:-2] + (4,))


def matrix_from_quaternion(quaternion, order: str) -> np.ndarray:
    """Rotation matrix(es) of quaternion(s) ``(..., 4)``; ``order`` is ``"xyzw"`` or ``"wxyz"``.

    The order has no default on purpose: ROS and scipy use ``xyzw``, Eigen's constructor and
    many papers ``wxyz``. A quaternion far from unit norm is an error (wrong columns or units).
    """
    q = np.asarray(quaternion, dtype=float)
    if order == "wxyz":
        q = q[..., [1, 2, 3, 0]]
    elif order != "xyzw":
        raise BadInputError(f"quaternion order {order!r} is unknown: use 'xyzw' or 'wxyz'")
    norm = np.linalg.norm(q, axis=-1)
    if not np.all(np.isfinite(q)) or np.any(np.abs(norm - 1.0) > 1e-3):
        raise BadInputError(
            f"quaternion {np.round(q, 6).tolist()} is not a unit quaternion (norm {norm}): "
            "check the component order and that no value is missing"
        )
    m = Rotation.from_quat(q.reshape(-1, 4)).as_matrix()
    return m.reshape(q.shape[:-1] + (3, 3))


def modified_rodrigues_from_matrix(rotation) -> np.ndarray:
    """Tsai & Lenz's modified Rodrigues vector ``P_r = 2 sin(theta/2) n`` (eq. 9), shape ``(..., 3)``.

    It is twice the vector part of the unit quaternion with ``w >= 0`` (theta in [0, pi]).
    """
    return 2.0 * quaternion_xyzw_from_matrix(rotation)[..., :3]


def matrix_from_modified_rodrigues(p_r) -> np.ndarray:
    """Rotation matrix from ``P_r`` (Tsai & Lenz eq. 10):

    ``R = (1 - |P_r|^2 / 2) I + 1/2 (P_r P_r^T + sqrt(4 - |P_r|^2) Skew(P_r))``.
    """
    p = np.asarray(p_r, dtype=float)
    sq = np.sum(p * p, axis=-1)[..., None, None]
    outer = p[..., :, None] * p[..., None, :]
    root = np.sqrt(np.clip(4.0 - sq, 0.0, None))
    return (1.0 - sq / 2.0) * np.eye(3) + 0.5 * (outer + root * skew(p))


def pose_vector_from_transform(a2b) -> np.ndarray:
    """UR-style pose vector(s) ``(..., 6)``: ``x, y, z`` (m), ``rx, ry, rz`` (rotation vector, rad)."""
    a2b = np.asarray(a2b, dtype=float)
    return np.concatenate([a2b[..., :3, 3], rotvec_from_matrix(a2b[..., :3, :3])], axis=-1)


def transform_from_pose_vector(pose) -> np.ndarray:
    """Transforms ``(..., 4, 4)`` from UR-style pose vectors ``(..., 6)`` (m, rotation vector in rad)."""
    pose = np.asarray(pose, dtype=float)
    return make_transform(matrix_from_rotvec(pose[..., 3:]), pose[..., :3])


def euler_from_matrix(rotation, sequence: str = "xyz") -> np.ndarray:
    """Euler angles (rad) for reports; ``sequence`` as scipy spells it (lower case: extrinsic)."""
    return Rotation.from_matrix(np.asarray(rotation, dtype=float)).as_euler(sequence)


def rotation_distance(rotation_a, rotation_b) -> np.ndarray:
    """Geodesic angle(s) (rad) between rotations ``(..., 3, 3)``: the angle of ``R_a^T R_b``."""
    ra = np.asarray(rotation_a, dtype=float)
    rb = np.asarray(rotation_b, dtype=float)
    return rotation_angle(np.swapaxes(ra, -1, -2) @ rb)


def transform_distance(a2b_1, a2b_2) -> tuple[np.ndarray, np.ndarray]:
    """Rotation (rad) and translation (m) differences between transforms ``(..., 4, 4)``."""
    a = np.asarray(a2b_1, dtype=float)
    b = np.asarray(a2b_2, dtype=float)
    return rotation_distance(a[..., :3, :3], b[..., :3, :3]), np.linalg.norm(
        a[..., :3, 3] - b[..., :3, 3], axis=-1
    )


def average_rotations(rotations, weights=None) -> np.ndarray:
    """Rotation average of ``(N, 3, 3)`` rotations, refined to the geodesic (Karcher) mean.

    Starts from the chordal L2 mean (scipy's quaternion eigenvector mean) and takes Gauss-Newton
    steps on SO(3) until the weighted mean of the residual rotation vectors vanishes.
    """
    rotations = np.asarray(rotations, dtype=float)
    if weights is None:
        weights = np.ones(len(rotations))
    weights = np.asarray(weights, dtype=float) / np.sum(weights)
    mean = Rotation.from_matrix(rotations).mean(weights=weights).as_matrix()
    for _ in range(20):
        residual = rotvec_from_matrix(mean.T @ rotations)
        step = weights @ residual
        mean = mean @ matrix_from_rotvec(step)
        if np.linalg.norm(step) < 1e-14:
            break
    return mean


def average_transforms(transforms, weights=None) -> np.ndarray:
    """Average of ``(N, 4, 4)`` transforms: rotation by :func:`average_rotations`, translation mean."""
    transforms = np.asarray(transforms, dtype=float)
    w = np.ones(len(transforms)) if weights is None else np.asarray(weights, dtype=float)
    translation = (w / w.sum()) @ transforms[:, :3, 3]
    return make_transform(average_rotations(transforms[:, :3, :3], w), translation)
