"""Tests of vsasfm.geometry (SE(3)/SO(3) helpers)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import expm
from scipy.spatial.transform import Rotation

from vsasfm.geometry import (
    look_at,
    pose,
    pose_from_tu,
    pose_inv,
    quat_from_rotvec,
    quat_multiply,
    quat_to_rot,
    rot_to_quat,
    se3_exp,
    se3_hat,
    se3_log,
    skew,
    so3_exp,
    so3_log,
    velocity_twist_matrix,
)

RNG = np.random.default_rng(20140531)


def _random_unit(n: int = 3) -> np.ndarray:
    v = RNG.normal(size=n)
    return v / np.linalg.norm(v)


def _rotvecs() -> list[np.ndarray]:
    """Rotation vectors covering 0, tiny, generic and near-pi angles."""
    angles = [0.0, 1e-14, 1e-9, 1e-6, 1e-4, 2e-4, 0.1, 1.0, 2.0, 2.6, 2.7, 3.0]
    angles += [math.pi - 1e-4, math.pi - 1e-7, math.pi - 1e-10]
    return [a * _random_unit() for a in angles] + [RNG.uniform(-1.8, 1.8, 3) for _ in range(20)]


ROTVECS = _rotvecs()


def _is_rotation(R: np.ndarray, tol: float = 1e-12) -> bool:
    return bool(np.abs(R.T @ R - np.eye(3)).max() < tol and abs(np.linalg.det(R) - 1) < tol)


# ---------------------------------------------------------------------------- SO(3)
def test_skew_is_cross_product() -> None:
    w, p = RNG.normal(size=3), RNG.normal(size=3)
    np.testing.assert_allclose(skew(w) @ p, np.cross(w, p), atol=1e-15)
    np.testing.assert_array_equal(skew(w), -skew(w).T)


@pytest.mark.parametrize("w", ROTVECS, ids=lambda w: f"|w|={np.linalg.norm(w):.3g}")
def test_so3_exp_matches_expm(w: np.ndarray) -> None:
    R = so3_exp(w)
    np.testing.assert_allclose(R, expm(skew(w)), atol=1e-14)
    assert _is_rotation(R)


@pytest.mark.parametrize("w", ROTVECS, ids=lambda w: f"|w|={np.linalg.norm(w):.3g}")
def test_so3_log_exp_round_trip(w: np.ndarray) -> None:
    w_back = so3_log(so3_exp(w))
    theta = np.linalg.norm(w)
    # Absolute accuracy ~ eps everywhere (also near 0 and near pi).
    np.testing.assert_allclose(w_back, w, atol=1e-12 if theta < 3.14 else 1e-9)


def test_so3_log_at_pi() -> None:
    for axis in (np.array([1.0, 0, 0]), np.array([0, 0, 1.0]), _random_unit()):
        R = so3_exp(math.pi * axis)
        w = so3_log(R)
        assert np.linalg.norm(w) == pytest.approx(math.pi, abs=1e-12)
        np.testing.assert_allclose(so3_exp(w), R, atol=1e-12)
        # either sign of the axis is a valid logarithm
        assert min(np.abs(w - math.pi * axis).max(), np.abs(w + math.pi * axis).max()) < 1e-9


def test_so3_log_matches_scipy() -> None:
    for _ in range(50):
        R = Rotation.random(random_state=RNG.integers(1 << 31)).as_matrix()
        np.testing.assert_allclose(so3_log(R), Rotation.from_matrix(R).as_rotvec(), atol=1e-10)


# ---------------------------------------------------------------------------- SE(3)
def _twists() -> list[np.ndarray]:
    out = []
    for w in ROTVECS:
        out.append(np.concatenate([RNG.normal(size=3), w]))
    out.append(np.zeros(6))
    out.append(np.array([0.3, -0.2, 0.1, 0.0, 0.0, 0.0]))
    return out


TWISTS = _twists()


@pytest.mark.parametrize("u", TWISTS, ids=lambda u: f"|w|={np.linalg.norm(u[3:]):.3g}")
def test_se3_exp_matches_expm(u: np.ndarray) -> None:
    np.testing.assert_allclose(se3_exp(u), expm(se3_hat(u)), atol=1e-13)


@pytest.mark.parametrize("u", TWISTS, ids=lambda u: f"|w|={np.linalg.norm(u[3:]):.3g}")
def test_se3_log_exp_round_trip(u: np.ndarray) -> None:
    tol = 1e-11 if np.linalg.norm(u[3:]) < 3.14 else 1e-6
    np.testing.assert_allclose(se3_log(se3_exp(u)), u, atol=tol)
    np.testing.assert_allclose(se3_exp(se3_log(se3_exp(u))), se3_exp(u), atol=1e-12)


def test_se3_exp_body_twist_composition() -> None:
    # constant body twist: exp(a u) exp(b u) = exp((a + b) u)
    u = np.array([0.1, -0.3, 0.2, 0.5, -0.4, 0.9])
    np.testing.assert_allclose(se3_exp(0.3 * u) @ se3_exp(0.5 * u), se3_exp(0.8 * u), atol=1e-14)


def test_pose_and_inverse() -> None:
    R = so3_exp(RNG.normal(size=3))
    t = RNG.normal(size=3)
    M = pose(R, t)
    np.testing.assert_array_equal(M[:3, :3], R)
    np.testing.assert_array_equal(M[:3, 3], t)
    np.testing.assert_array_equal(M[3], [0, 0, 0, 1])
    np.testing.assert_allclose(pose_inv(M) @ M, np.eye(4), atol=1e-14)
    np.testing.assert_allclose(pose_inv(M), np.linalg.inv(M), atol=1e-14)


def test_pose_from_tu() -> None:
    t, tu = RNG.normal(size=3), RNG.normal(size=3)
    M = pose_from_tu(t, tu)
    np.testing.assert_allclose(M[:3, :3], so3_exp(tu), atol=0)
    np.testing.assert_array_equal(M[:3, 3], t)


def test_velocity_twist_matrix_is_adjoint() -> None:
    aMb = pose_from_tu(RNG.normal(size=3), RNG.normal(size=3))
    V = velocity_twist_matrix(aMb)
    R, t = aMb[:3, :3], aMb[:3, 3]
    np.testing.assert_allclose(V[:3, :3], R, atol=0)
    np.testing.assert_allclose(V[3:, 3:], R, atol=0)
    np.testing.assert_allclose(V[:3, 3:], skew(t) @ R, atol=1e-15)
    np.testing.assert_array_equal(V[3:, :3], np.zeros((3, 3)))
    # A frame b moving with body twist u_b carries a rigidly attached frame a whose body
    # twist is aVb u_b (aMb is the pose of b in a).
    u_b = RNG.normal(size=6)
    u_a = se3_log(aMb @ se3_exp(1e-3 * u_b) @ pose_inv(aMb)) / 1e-3
    np.testing.assert_allclose(u_a, V @ u_b, atol=1e-12)
    np.testing.assert_allclose(velocity_twist_matrix(pose_inv(aMb)), np.linalg.inv(V), atol=1e-12)


# ---------------------------------------------------------------------------- quaternions
def test_quaternion_round_trip_and_scipy() -> None:
    for _ in range(200):
        q = RNG.normal(size=4)
        q /= np.linalg.norm(q)
        R = quat_to_rot(q)
        assert _is_rotation(R)
        xyzw = np.r_[q[1:], q[0]]
        np.testing.assert_allclose(R, Rotation.from_quat(xyzw).as_matrix(), atol=1e-14)
        q_back = rot_to_quat(R)
        assert q_back[0] >= 0.0
        np.testing.assert_allclose(q_back, q if q[0] >= 0 else -q, atol=1e-14)
        np.testing.assert_allclose(quat_to_rot(q_back), R, atol=1e-14)


def test_rot_to_quat_special_rotations() -> None:
    for w in (np.zeros(3), [math.pi, 0, 0], [0, math.pi, 0], [0, 0, math.pi], [0, 0, 1e-12]):
        R = so3_exp(np.asarray(w, float))
        q = rot_to_quat(R)
        assert q[0] >= 0 and abs(np.linalg.norm(q) - 1) < 1e-15
        np.testing.assert_allclose(quat_to_rot(q), R, atol=1e-15)


def test_quat_to_rot_normalizes() -> None:
    q = np.array([2.0, 0.0, 0.0, 2.0])
    np.testing.assert_allclose(quat_to_rot(q), so3_exp([0, 0, math.pi / 2]), atol=1e-15)


def test_quat_multiply_and_rotvec() -> None:
    for w1, w2 in zip(ROTVECS[:-1], ROTVECS[1:], strict=True):
        q1, q2 = quat_from_rotvec(w1), quat_from_rotvec(w2)
        np.testing.assert_allclose(quat_to_rot(q1), so3_exp(w1), atol=1e-14)
        np.testing.assert_allclose(
            quat_to_rot(quat_multiply(q1, q2)), so3_exp(w1) @ so3_exp(w2), atol=1e-14
        )


# ---------------------------------------------------------------------------- look_at
def test_look_at_axes() -> None:
    eye, target, up = np.array([1.0, 2.0, 3.0]), np.array([0.5, -1.0, 0.2]), np.array([0, 0, 1])
    M = look_at(eye, target, up)
    assert _is_rotation(M[:3, :3])
    np.testing.assert_array_equal(M[:3, 3], eye)
    z = (target - eye) / np.linalg.norm(target - eye)
    np.testing.assert_allclose(M[:3, 2], z, atol=1e-15)
    y = M[:3, 1]
    assert abs(y @ z) < 1e-15
    # y is -up projected on the image plane: maximal alignment with -up among y _|_ z
    y_best = -(up - (up @ z) * z)
    np.testing.assert_allclose(y, y_best / np.linalg.norm(y_best), atol=1e-15)
    # the target projects at the image centre, a point above it (along up) to y < 0
    cMw = pose_inv(M)
    p = cMw @ np.r_[target + 0.1 * up, 1.0]
    assert p[2] > 0 and p[1] < 0


def test_look_at_straight_down() -> None:
    M = look_at([0, 0, 1.0], [0, 0, 0.0], [0, 1.0, 0])
    np.testing.assert_allclose(M[:3, 2], [0, 0, -1], atol=1e-15)
    np.testing.assert_allclose(M[:3, 1], [0, -1, 0], atol=1e-15)
    np.testing.assert_allclose(M[:3, 0], [1, 0, 0], atol=1e-15)


def test_look_at_errors() -> None:
    with pytest.raises(ValueError, match="target"):
        look_at([0, 0, 0], [0, 0, 0], [0, 0, 1])
    with pytest.raises(ValueError, match="up"):
        look_at([0, 0, 0], [0, 0, 1], [0, 0, 2])
    with pytest.raises(ValueError, match="up"):
        look_at([0, 0, 0], [0, 0, 1], [0, 0, 0])
    with pytest.raises(ValueError, match="eye"):
        look_at([0, 0], [0, 0, 1], [0, 1, 0])
    with pytest.raises(ValueError, match="eye"):
        look_at([0, np.nan, 0], [0, 0, 1], [0, 1, 0])


# ---------------------------------------------------------------------------- bad inputs
@pytest.mark.parametrize(
    ("func", "args", "name"),
    [
        (skew, (np.zeros(4),), "w"),
        (so3_exp, (np.zeros((3, 1)),), "w"),
        (so3_log, (np.eye(4),), "R"),
        (se3_hat, (np.zeros(5),), "twist"),
        (se3_exp, (np.zeros(3),), "twist"),
        (se3_log, (np.eye(3),), "M"),
        (pose, (np.eye(3), np.zeros(4)), "t"),
        (pose, (np.eye(2), np.zeros(3)), "R"),
        (pose_inv, (np.eye(3),), "M"),
        (pose_from_tu, (np.zeros(3), np.zeros(2)), "thetau"),
        (velocity_twist_matrix, (np.eye(3),), "aMb"),
        (quat_to_rot, (np.zeros(3),), "q"),
        (quat_to_rot, (np.zeros(4),), "q"),
        (rot_to_quat, (np.zeros(4),), "R"),
        (quat_multiply, (np.zeros(4), np.zeros(3)), "q2"),
        (quat_from_rotvec, (np.zeros(4),), "w"),
        (look_at, (np.zeros(3), np.ones(3), np.zeros(2)), "up"),
    ],
)
def test_bad_inputs_raise_value_error_naming_argument(func, args, name) -> None:
    with pytest.raises(ValueError, match=rf"^{name}\b"):
        func(*args)
