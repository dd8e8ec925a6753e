"""Tests of hecal.geometry.screw: Chen's (1991) screw decomposition and the screw congruence theorem.

Ground truth is built from screws written down directly (a rotation by theta about a line
through a point p along n, then a slide d along n), independently of the code under test.
"""

from __future__ import annotations

import numpy as np
import pytest

from hecal.geometry.screw import (
    Screws,
    axis_angle_between,
    line_distance,
    screws_from_transforms,
    transforms_from_screws,
)
from hecal.geometry.se3 import invert


def rodrigues(axis, angle):
    n = np.asarray(axis, dtype=float)
    n = n / np.linalg.norm(n)
    k = np.array([[0, -n[2], n[1]], [n[2], 0, -n[0]], [-n[1], n[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * (k @ k)


def unit(v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def screw_motion(n, theta, p, d):
    """Rotation by ``theta`` about the line through ``p`` along ``n``, then ``d`` along ``n``."""
    n = unit(n)
    r = rodrigues(n, theta)
    m = np.eye(4)
    m[:3, :3] = r
    m[:3, 3] = p - r @ p + d * n
    return m


def random_transform(rng):
    m = np.eye(4)
    m[:3, :3] = rodrigues(rng.normal(size=3), rng.uniform(0, np.pi))
    m[:3, 3] = rng.uniform(-1, 1, size=3)
    return m


def apply(m, p):
    return m[:3, :3] @ p + m[:3, 3]


@pytest.fixture
def rng():
    return np.random.default_rng(1991)


def random_motions(rng, count=40, min_angle=1e-3, max_angle=np.pi - 1e-3):
    out = []
    for _ in range(count):
        m = np.eye(4)
        m[:3, :3] = rodrigues(rng.normal(size=3), rng.uniform(min_angle, max_angle))
        m[:3, 3] = rng.uniform(-1, 1, size=3)
        out.append(m)
    return np.stack(out)


# --- decomposition of motions with a known screw ---------------------------------------------


def test_known_screw_is_recovered(rng):
    for _ in range(30):
        n = unit(rng.normal(size=3))
        theta = rng.uniform(0.01, np.pi - 0.01)
        p = rng.uniform(-1, 1, size=3)
        d = rng.uniform(-0.5, 0.5)
        s = screws_from_transforms(screw_motion(n, theta, p, d))
        assert len(s) == 1
        assert s.theta[0] == pytest.approx(theta, abs=1e-12)
        assert np.allclose(s.n[0], n, atol=1e-12)
        assert s.d[0] == pytest.approx(d, abs=1e-12)
        # c is the foot of the perpendicular from the origin onto the axis line
        assert np.allclose(s.c[0], p - (p @ n) * n, atol=1e-10)


def test_round_trip_random_motions(rng):
    motions = random_motions(rng)
    s = screws_from_transforms(motions)
    assert s.theta.shape == (40,) and s.n.shape == (40, 3)
    assert s.d.shape == (40,) and s.c.shape == (40, 3)
    assert np.allclose(transforms_from_screws(s), motions, atol=1e-10)


def test_c_is_perpendicular_to_n_and_n_is_unit(rng):
    s = screws_from_transforms(random_motions(rng))
    assert np.allclose(np.einsum("ij,ij->i", s.c, s.n), 0.0, atol=1e-10)
    assert np.allclose(np.linalg.norm(s.n, axis=1), 1.0)
    assert np.all((s.theta >= 0) & (s.theta <= np.pi))


def test_axis_points_slide_along_the_axis(rng):
    motions = random_motions(rng)
    s = screws_from_transforms(motions)
    for m, c, n, d in zip(motions, s.c, s.n, s.d, strict=True):
        # the rotation part fixes the axis line: c -> c + d n, and any c + k n -> c + (k + d) n
        assert np.allclose(apply(m, c), c + d * n, atol=1e-10)
        assert np.allclose(apply(m, c + 0.7 * n), c + (0.7 + d) * n, atol=1e-10)
        # d is the translation component along n
        assert d == pytest.approx(m[:3, 3] @ n, abs=1e-12)


def test_half_turn(rng):
    n = unit([0.3, -0.4, 0.8])
    p = np.array([0.2, 0.5, -0.1])
    for d in (0.0, 0.25):
        m = screw_motion(n, np.pi, p, d)
        s = screws_from_transforms(m)
        assert s.theta[0] == pytest.approx(np.pi, abs=1e-9)
        # the sign of n is arbitrary at pi, the line and the motion are not
        assert abs(s.n[0] @ n) == pytest.approx(1.0, abs=1e-9)
        assert np.allclose(s.c[0], p - (p @ n) * n, atol=1e-8)
        assert abs(s.d[0]) == pytest.approx(d, abs=1e-9)
        assert np.allclose(apply(m, s.c[0]), s.c[0] + s.d[0] * s.n[0], atol=1e-8)
        assert np.allclose(transforms_from_screws(s)[0], m, atol=1e-8)


def test_small_rotation_round_trip():
    # cot(theta/2) is large: c must still be right
    n = unit([1.0, 2.0, -0.5])
    p = np.array([0.4, -0.3, 0.2])
    m = screw_motion(n, 1e-4, p, 0.05)
    s = screws_from_transforms(m)
    assert np.allclose(s.c[0], p - (p @ n) * n, atol=1e-6)
    assert s.d[0] == pytest.approx(0.05, abs=1e-12)
    assert np.allclose(transforms_from_screws(s)[0], m, atol=1e-12)


def test_pure_translation():
    t = np.array([0.3, -0.4, 0.0])
    m = np.eye(4)
    m[:3, 3] = t
    s = screws_from_transforms(m)
    assert s.theta[0] == 0.0
    assert np.allclose(s.n[0], t / 0.5)
    assert s.d[0] == pytest.approx(0.5)
    assert np.allclose(s.c[0], 0.0)
    assert np.all(np.isfinite(s.c))
    assert np.allclose(transforms_from_screws(s)[0], m, atol=1e-15)


def test_identity():
    s = screws_from_transforms(np.eye(4))
    assert s.theta[0] == 0.0 and s.d[0] == 0.0
    assert np.allclose(s.c[0], 0.0)
    assert np.linalg.norm(s.n[0]) == pytest.approx(1.0)
    assert np.all(np.isfinite(s.n))
    assert np.allclose(transforms_from_screws(s)[0], np.eye(4))


def test_below_min_angle_is_a_translation():
    m = screw_motion([0, 0, 1], 1e-12, np.array([1.0, 0, 0]), 0.0)
    m[:3, 3] += [0.0, 0.2, 0.0]
    s = screws_from_transforms(m, min_angle=1e-9)
    assert np.allclose(s.c[0], 0.0)
    assert np.all(np.isfinite(s.c)) and np.all(np.isfinite(s.n))


def test_mixed_batch(rng):
    translation = np.eye(4)
    translation[:3, 3] = [0.0, 0.0, -0.2]
    motions = np.stack([np.eye(4), translation, *random_motions(rng, 3)])
    s = screws_from_transforms(motions)
    assert len(s) == 5
    assert np.allclose(s.n[1], [0, 0, -1]) and s.d[1] == pytest.approx(0.2)
    assert np.allclose(transforms_from_screws(s), motions, atol=1e-10)


def test_transforms_from_screws_of_a_written_screw():
    s = Screws(theta=np.array([np.pi / 2]), n=np.array([[0.0, 0.0, 1.0]]),
               d=np.array([0.1]), c=np.array([[1.0, 0.0, 0.0]]))
    m = transforms_from_screws(s)[0]
    # 90 deg about the vertical line through (1, 0, 0), then 0.1 up: the origin goes to (1, -1, .1)
    assert np.allclose(apply(m, np.zeros(3)), [1.0, -1.0, 0.1])
    assert np.allclose(apply(m, [1.0, 0.0, 0.0]), [1.0, 0.0, 0.1])


# --- Chen's screw congruence theorem ---------------------------------------------------------


@pytest.mark.parametrize("seed", range(5))
def test_screw_congruence(seed):
    rng = np.random.default_rng(seed)
    x = random_transform(rng)  # e.g. cam2gripper
    r_x, t_x = x[:3, :3], x[:3, 3]
    a = random_motions(rng, 30, min_angle=0.05, max_angle=np.pi - 0.05)
    b = invert(x) @ a @ x  # A X = X B
    assert np.allclose(a @ x, x @ b, atol=1e-12)
    sa, sb = screws_from_transforms(a), screws_from_transforms(b)
    assert np.allclose(sa.theta, sb.theta, atol=1e-10)
    assert np.allclose(sa.d, sb.d, atol=1e-10)
    assert np.allclose(sa.n, sb.n @ r_x.T, atol=1e-10)
    n_a = sa.n
    expected_c_a = sb.c @ r_x.T + t_x - (n_a @ t_x)[:, None] * n_a
    assert np.allclose(sa.c, expected_c_a, atol=1e-9)


def test_congruence_maps_the_camera_axis_line_onto_the_robot_axis_line(rng):
    x = random_transform(rng)
    a = random_motions(rng, 10, min_angle=0.1, max_angle=3.0)
    b = invert(x) @ a @ x
    sa, sb = screws_from_transforms(a), screws_from_transforms(b)
    # X maps the line {c_B + k n_B} onto {c_A + k n_A}
    mapped_c = sb.c @ x[:3, :3].T + x[:3, 3]
    mapped_n = sb.n @ x[:3, :3].T
    assert np.allclose(line_distance(mapped_c, mapped_n, sa.c, sa.n), 0.0, atol=1e-9)
    assert np.allclose(axis_angle_between(mapped_n, sa.n), 0.0, atol=1e-6)


# --- line_distance, axis_angle_between -------------------------------------------------------


def test_line_distance_parallel_lines():
    z = np.array([0.0, 0.0, 1.0])
    assert line_distance([0, 0, 0], z, [3.0, 4.0, 0.0], z) == pytest.approx(5.0)
    # antiparallel, and the second point anywhere along its line
    assert line_distance([0, 0, 0], z, [3.0, 4.0, 7.0], -z) == pytest.approx(5.0)


def test_line_distance_skew_lines():
    x = np.array([1.0, 0.0, 0.0])
    y = np.array([0.0, 1.0, 0.0])
    assert line_distance([0, 0, 0], x, [0.0, 0.0, 2.0], y) == pytest.approx(2.0)
    # points moved along their own lines do not change the distance
    assert line_distance([5.0, 0, 0], x, [0.0, -3.0, 2.0], y) == pytest.approx(2.0)
    d = unit([1.0, 1.0, 0.0])
    assert line_distance([0, 0, 0], x, [0.0, 0.0, -1.5], d) == pytest.approx(1.5)


def test_line_distance_intersecting_and_identical_lines():
    x = np.array([1.0, 0.0, 0.0])
    y = np.array([0.0, 1.0, 0.0])
    assert line_distance([2.0, 0, 0], x, [0.0, 5.0, 0.0], y) == pytest.approx(0.0, abs=1e-12)
    assert line_distance([0, 0, 0], x, [4.0, 0.0, 0.0], x) == pytest.approx(0.0, abs=1e-12)
    assert line_distance([0, 0, 0], x, [4.0, 0.0, 0.0], -x) == pytest.approx(0.0, abs=1e-12)


def test_line_distance_is_batched():
    z = np.tile([0.0, 0.0, 1.0], (3, 1))
    c2 = np.array([[1.0, 0, 0], [0, 2.0, 0], [0, 0, 3.0]])
    assert np.allclose(line_distance(np.zeros((3, 3)), z, c2, z), [1.0, 2.0, 0.0])


def test_axis_angle_between():
    x, y = np.array([1.0, 0, 0]), np.array([0, 1.0, 0])
    assert axis_angle_between(x, y) == pytest.approx(np.pi / 2)
    assert axis_angle_between(x, -x) == pytest.approx(0.0, abs=1e-7)
    assert axis_angle_between(x, x) == pytest.approx(0.0, abs=1e-7)
    assert axis_angle_between(x, unit([1.0, 1.0, 0])) == pytest.approx(np.pi / 4)
    assert axis_angle_between(x, unit([-1.0, 1.0, 0])) == pytest.approx(np.pi / 4)
    batch = axis_angle_between(np.stack([x, x]), np.stack([y, -x]))
    assert np.allclose(batch, [np.pi / 2, 0.0], atol=1e-7)
