"""URDF arms (Pinocchio kinematics): every shipped URDF through the same Jacobian checks, the
gantry URDF against the built-in Afma6 (kinematics and whole runs), IK round trips, bad
URDFs and bad configurations."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

pin = pytest.importorskip("pinocchio")

import vsasfm  # noqa: E402
from vsasfm.geometry import pose_from_tu, pose_inv, se3_log, so3_log  # noqa: E402
from vsasfm.robots import make_robot  # noqa: E402
from vsasfm.robots.afma6 import TOOL_CCMOP_EMC, Afma6  # noqa: E402
from vsasfm.robots.ik import dls_ik  # noqa: E402
from vsasfm.robots.urdf import URDF_DIR, UrdfError, UrdfRobot, shipped_urdfs  # noqa: E402
from vsasfm.sim.config import ConfigError, load, typed  # noqa: E402
from vsasfm.sim.scene import PoseInfeasible, build_scene, home_configuration  # noqa: E402
from vsasfm.sim.simulator import engine_for, simulate  # noqa: E402

SCENARIO = Path(vsasfm.__file__).resolve().parent / "configs" / "default.toml"
GANTRY = URDF_DIR / "afma6.urdf"
URDF_KEYS = ['robot.name="urdf"', 'robot.urdf="package:afma6.urdf"',
             'robot.camera_frame="camera"']


def _camera_frame(path: Path) -> str:
    """The convention of the shipped URDFs: a ``camera`` link; else the model's last frame."""
    m = pin.buildModelFromUrdf(str(path))
    return "camera" if m.existFrame("camera") else m.frames[m.nframes - 1].name


def _robot(path: Path) -> UrdfRobot:
    return UrdfRobot(path, _camera_frame(path))


def _cfg(*overrides: str) -> dict:
    return load(SCENARIO, overrides=['sensing.mode="ideal"', *overrides], profile="paper")


def _same_runs(a, b, tol: float = 1e-9) -> None:
    """As ``tests/test_core.py``: same end, same ticks, every trace column within ``tol``
    (relative above 1)."""
    assert a.summary["end_reason"] == b.summary["end_reason"]
    assert a.summary["n_ticks"] == b.summary["n_ticks"]
    for c in a.trace:
        x, y = a.trace[c], b.trace[c]
        if x.size == 0:
            continue
        err = np.abs(x - y) / np.maximum(1.0, np.abs(y))
        assert float(np.nanmax(err)) <= tol, c


# ----------------------------------------------------------------------------- every URDF
@pytest.mark.parametrize("path", shipped_urdfs(), ids=lambda p: p.name)
def test_jacobians_central_differences(path):
    """J_C against the twist of central differences of the pose (se3_log of the relative
    pose, camera frame); J_C_dot against central differences of J_C along q + t q_dot."""
    robot = _robot(path)
    rng = np.random.default_rng(0)
    n = robot.n_dof
    h = 1e-6
    for _ in range(10):
        q = robot.random_q(rng, margin=0.05)
        qd = rng.normal(0.0, 0.5, n)
        J = robot.camera_jacobian(q)
        assert J.shape == (6, n)
        for j in range(n):
            dq = np.zeros(n)
            dq[j] = h
            tw = se3_log(pose_inv(robot.camera_pose(q - dq)) @ robot.camera_pose(q + dq)) / (2 * h)
            np.testing.assert_allclose(J[:, j], tw, atol=1e-7)
        Jd = (robot.camera_jacobian(q + h * qd) - robot.camera_jacobian(q - h * qd)) / (2 * h)
        np.testing.assert_allclose(robot.camera_jacobian_dot(q, qd), Jd, atol=1e-7)


@pytest.mark.parametrize("path", shipped_urdfs(), ids=lambda p: p.name)
def test_ik_round_trip(path):
    """dls_ik from a seed near a random configuration reaches its camera pose."""
    robot = _robot(path)
    rng = np.random.default_rng(1)
    for _ in range(5):
        q_true = robot.random_q(rng, margin=0.15)
        wMc = robot.camera_pose(q_true)
        q = dls_ik(robot, wMc, q_true + rng.normal(0.0, 0.05, robot.n_dof))
        M = robot.camera_pose(q)
        assert np.abs(M[:3, 3] - wMc[:3, 3]).max() < 1e-9
        assert np.abs(so3_log(M[:3, :3].T @ wMc[:3, :3])).max() < 1e-9
        assert not robot.limits_violated(q)


@pytest.mark.parametrize("path", shipped_urdfs(), ids=lambda p: p.name)
def test_limits_and_cache(path):
    robot = _robot(path)
    lo, hi = robot.joint_limits()
    assert lo.shape == hi.shape == (robot.n_dof,) and np.all(lo < hi)
    vmax = robot.velocity_limits()
    assert vmax is None or (vmax.shape == (robot.n_dof,) and np.all(vmax > 0))
    mid = robot.middle_q()
    assert not robot.limits_violated(mid)
    # the cache: the same q with a new q_dot, and results that do not alias it
    rng = np.random.default_rng(2)
    q = robot.random_q(rng, 0.1)
    a, b = rng.normal(size=robot.n_dof), rng.normal(size=robot.n_dof)
    Ja = robot.camera_jacobian_dot(q, a)
    Jb = robot.camera_jacobian_dot(q, b)
    J = robot.camera_jacobian(q)
    J[:] = 0.0
    Ja[:] = 0.0
    fresh = UrdfRobot(robot.urdf_path, robot.camera_frame)
    np.testing.assert_array_equal(robot.camera_jacobian(q), fresh.camera_jacobian(q))
    np.testing.assert_array_equal(robot.camera_jacobian_dot(q, a), fresh.camera_jacobian_dot(q, a))
    np.testing.assert_array_equal(Jb, fresh.camera_jacobian_dot(q, b))
    bad = hi + 0.1
    assert robot.limits_violated(bad) == list(range(robot.n_dof))


def test_jacobian_dot_is_the_spatial_not_the_classical_acceleration():
    """J_C_dot q_dot = Pinocchio's LOCAL spatial acceleration at q_ddot = 0; the classical
    one differs by w x v on the linear part (the module notes)."""
    robot = _robot(GANTRY)
    m = robot.model
    d = m.createData()
    fid = m.getFrameId("camera")
    rng = np.random.default_rng(3)
    q = robot.random_q(rng, 0.1)
    qd = rng.normal(0.0, 1.0, 6)
    pin.forwardKinematics(m, d, q, qd, np.zeros(6))
    a_sp = pin.getFrameAcceleration(m, d, fid, pin.LOCAL).vector
    a_cl = pin.getFrameClassicalAcceleration(m, d, fid, pin.LOCAL).vector
    drift = robot.camera_jacobian_dot(q, qd) @ qd
    np.testing.assert_allclose(drift, a_sp, atol=1e-12)
    u = robot.camera_jacobian(q) @ qd
    np.testing.assert_allclose(a_cl[:3] - a_sp[:3], np.cross(u[3:], u[:3]), atol=1e-12)
    assert np.abs(np.cross(u[3:], u[:3])).max() > 1e-3  # the two really differ here


# ----------------------------------------------------------------------------- the gantry
def test_gantry_urdf_matches_afma6_kinematics():
    """Pose and J_C to 1e-12, J_C_dot to 1e-10, limits equal: camera link and the
    link_c + eMc (operational frame) variants, against Afma6(coupl_56=0)."""
    ref = Afma6(coupl_56=0.0)
    variants = [UrdfRobot(GANTRY, "camera"),
                UrdfRobot(GANTRY, "link_c", eMc=np.array(TOOL_CCMOP_EMC))]
    rng = np.random.default_rng(4)
    for robot in variants:
        lo, hi = robot.joint_limits()
        np.testing.assert_array_equal(lo, ref.q_min)
        np.testing.assert_array_equal(hi, ref.q_max)
        assert robot.n_dof == robot.nq == 6
        for _ in range(50):
            q = rng.uniform(ref.q_min, ref.q_max)
            qd = rng.normal(0.0, 1.0, 6)
            assert np.abs(robot.camera_pose(q) - ref.camera_pose(q)).max() < 1e-12
            assert np.abs(robot.camera_jacobian(q) - ref.camera_jacobian(q)).max() < 1e-12
            assert np.abs(robot.camera_jacobian_dot(q, qd)
                          - ref.camera_jacobian_dot(q, qd)).max() < 1e-10
    v = variants[0].velocity_limits()
    np.testing.assert_array_equal(v, [0.2, 0.2, 0.2, 0.7, 0.7, 0.7])


@pytest.fixture(scope="module")
def gantry_scenes():
    cfg = _cfg(*URDF_KEYS, "run.duration_s=3.0")
    scene = build_scene(cfg)
    return cfg, scene


def test_gantry_urdf_scene_and_ik(gantry_scenes):
    """The URDF scene's home is scene.home_q (6 values = nq); its q0 (dls_ik) is the
    gantry's closed-form IK solution from the same seed."""
    cfg, scene = gantry_scenes
    c = typed(cfg)
    assert isinstance(scene.robot, UrdfRobot)
    np.testing.assert_array_equal(scene.q_star, c.scene.home_q)
    ref = Afma6(coupl_56=0.0)
    q_ref = ref.inverse_kinematics(scene.wMc0, scene.q_star)
    np.testing.assert_allclose(scene.q0, q_ref, atol=1e-8)
    assert np.abs(scene.robot.camera_pose(scene.q0) - scene.wMc0).max() < 1e-10


@pytest.mark.parametrize("mode", ["ideal", "camera"])
def test_gantry_urdf_whole_run_matches_fused_afma6(gantry_scenes, mode):
    """The URDF robot on the stepped engine (Pinocchio kinematics per tick) against
    Afma6(coupl_56=0) on the fused engine (compiled kinematics), from the same scene:
    the whole 3 s trace to 1e-9. The URDF carries ViSP's velocity limits, which the built-in
    model does not: they are switched off here (``robot.velocity_limits = "off"``)."""
    cfg, scene = gantry_scenes
    cfg = load(None, base=cfg, overrides=[f'sensing.mode="{mode}"',
                                          'robot.velocity_limits="off"'], profile="paper")
    ref_scene = dataclasses.replace(scene, robot=Afma6(coupl_56=0.0))
    ref_cfg = load(None, base=cfg, overrides=['robot.name="gantry"', 'robot.urdf=""',
                                              'robot.camera_frame=""'], profile="paper")
    assert engine_for(cfg, scene) == "fused"
    assert engine_for(ref_cfg, ref_scene) == "fused"
    a = simulate(cfg, scene=scene)
    b = simulate(ref_cfg, scene=ref_scene)
    assert a.summary["end_reason"] == "completed"
    _same_runs(a, b, 1e-9)


# ----------------------------------------------------------------------------- bad URDFs
_LINKS1 = '<link name="base"/><link name="l1"/>'
_LINKS = _LINKS1 + '<link name="l2"/>'
_J1 = ('<joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>'
       '<axis xyz="0 0 1"/><limit lower="-1" upper="1" velocity="1" effort="1"/></joint>')


_J2_MIMIC = ('<joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/>'
             '<axis xyz="0 0 1"/><limit lower="-1" upper="1" velocity="1" effort="1"/>'
             '<mimic joint="j1" multiplier="2"/></joint>')


def _write(tmp_path: Path, body: str, name: str = "arm.urdf") -> Path:
    p = tmp_path / name
    p.write_text(f'<?xml version="1.0"?><robot name="arm">{body}</robot>')
    return p


@pytest.mark.parametrize("second,match", [
    (_J2_MIMIC, "mimic"),
    ('<joint name="j2" type="floating"><parent link="l1"/><child link="l2"/></joint>',
     "floating"),
    ('<joint name="j2" type="planar"><parent link="l1"/><child link="l2"/>'
     '<axis xyz="0 0 1"/></joint>', "planar"),
])
def test_unsupported_joints(tmp_path, second, match):
    p = _write(tmp_path, _LINKS + _J1 + second)
    with pytest.raises(UrdfError, match=match) as exc:
        UrdfRobot(p, "l2")
    assert exc.value.arg == "urdf_path" and str(exc.value).startswith("urdf_path:")


def test_bad_files_and_frames(tmp_path):
    with pytest.raises(UrdfError, match="urdf_path: no such file"):
        UrdfRobot(tmp_path / "nope.urdf", "camera")
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='x'><link name='a'></robot>")
    with pytest.raises(UrdfError, match="urdf_path: .*not well-formed"):
        UrdfRobot(bad, "a")
    notu = tmp_path / "other.urdf"
    notu.write_text("<sdf/>")
    with pytest.raises(UrdfError, match="urdf_path: .*<sdf>"):
        UrdfRobot(notu, "a")
    p = _write(tmp_path, _LINKS1 + _J1)
    with pytest.raises(UrdfError, match="camera_frame: 'tool' is not a frame") as exc:
        UrdfRobot(p, "tool")
    assert exc.value.arg == "camera_frame"
    with pytest.raises(UrdfError, match="eMc"):
        UrdfRobot(p, "l1", eMc=np.diag([2.0, 1.0, 1.0, 1.0]))
    with pytest.raises(UrdfError, match="no movable joint"):
        UrdfRobot(_write(tmp_path, '<link name="a"/>', "fixed.urdf"), "a")


def test_continuous_joint_is_an_angle(tmp_path):
    """A continuous joint is one angle in q (Pinocchio's (cos, sin) made inside), no limit."""
    body = (_LINKS + '<joint name="j1" type="continuous"><parent link="base"/>'
            '<child link="l1"/><axis xyz="0 0 1"/></joint>'
            '<joint name="j2" type="prismatic"><parent link="l1"/><child link="l2"/>'
            '<origin xyz="0.3 0 0" rpy="0.2 0.1 0"/><axis xyz="1 0 0"/>'
            '<limit lower="-0.1" upper="0.2" velocity="0.5" effort="1"/></joint>')
    robot = UrdfRobot(_write(tmp_path, body), "l2")
    assert robot.n_dof == robot.nq == 2 and robot.model.nq == 3
    lo, hi = robot.joint_limits()
    assert np.isinf(lo[0]) and np.isinf(hi[0]) and (lo[1], hi[1]) == (-0.1, 0.2)
    np.testing.assert_array_equal(robot.velocity_limits(), [np.inf, 0.5])
    np.testing.assert_array_equal(robot.middle_q(), [0.0, 0.05])
    q, qd, h = np.array([2.5, 0.05]), np.array([0.7, -0.3]), 1e-6
    M = robot.camera_pose(q)
    r = 0.3 + 0.05 * np.cos(0.1)  # the prismatic axis is x tilted by Ry(0.1)
    np.testing.assert_allclose(M[:3, 3], [r * np.cos(2.5), r * np.sin(2.5),
                                          -0.05 * np.sin(0.1)], atol=1e-12)
    J = robot.camera_jacobian(q)
    for j in range(2):
        dq = np.zeros(2)
        dq[j] = h
        tw = se3_log(pose_inv(robot.camera_pose(q - dq)) @ robot.camera_pose(q + dq)) / (2 * h)
        np.testing.assert_allclose(J[:, j], tw, atol=1e-8)
    Jd = (robot.camera_jacobian(q + h * qd) - robot.camera_jacobian(q - h * qd)) / (2 * h)
    np.testing.assert_allclose(robot.camera_jacobian_dot(q, qd), Jd, atol=1e-8)


def test_home_is_the_middle_of_the_ranges_only_when_home_q_is_not_set(tmp_path):
    """``scene.home_q`` left at its default: the middle of the ranges; given with another
    length than the arm's: an error naming the key, the count and the joints (never a
    silent replacement)."""
    body = _LINKS1 + _J1.replace('lower="-1"', 'lower="-0.5"')
    robot = UrdfRobot(_write(tmp_path, body), "l1")
    sc = typed(_cfg()).scene  # home_q at its default (6 values), the arm 1 joint
    np.testing.assert_array_equal(home_configuration(robot, sc), [0.25])
    sc = typed(_cfg("scene.home_q=[0.1, 0.2]")).scene
    with pytest.raises(ConfigError, match=r"scene\.home_q: has 2 values but robot 'urdf:arm' "
                                          r"has 1 active joints \(j1\)"):
        home_configuration(robot, sc)


# ----------------------------------------------------------------------------- configuration
def test_config_errors_name_the_key(tmp_path):
    with pytest.raises(ConfigError, match=r"robot\.urdf: required"):
        _cfg('robot.name="urdf"', 'robot.camera_frame="camera"')
    with pytest.raises(ConfigError, match=r"robot\.camera_frame: required"):
        _cfg('robot.name="urdf"', 'robot.urdf="package:afma6.urdf"')
    with pytest.raises(ConfigError, match=r"robot\.urdf: goes with robot\.name='urdf'"):
        _cfg('robot.urdf="package:afma6.urdf"')
    with pytest.raises(ConfigError, match=r"robot\.eMc: goes with"):
        _cfg("robot.eMc=[0.0, 0.0, 0.1, 0.0, 0.0, 0.0]")
    with pytest.raises(ConfigError, match=r"robot\.plant: 'mujoco'"):
        _cfg('robot.name="free"', 'robot.plant="mujoco"')
    cases = [
        (f'robot.urdf="{tmp_path / "nope.urdf"}"', r"robot\.urdf: no such file"),
        ('robot.camera_frame="tool0"', r"robot\.camera_frame: 'tool0' is not a frame"),
    ]
    mimic = _write(tmp_path, _LINKS + _J1 + _J2_MIMIC, "mimic.urdf")
    cases.append((f'robot.urdf="{mimic}"', r"robot\.camera_frame: 'camera' is not a frame"))
    cases.append((f'robot.urdf="{mimic}"\nrobot.camera_frame="l2"', r"robot\.urdf: .*mimic"))
    for override, match in cases:
        cfg = _cfg(*URDF_KEYS, *override.split("\n"))
        with pytest.raises(ConfigError, match=match):
            build_scene(cfg)
    cfg = _cfg(*URDF_KEYS, "scene.init_translation_m=[0.0, 0.0, -3.0]",
               "scene.init_rotation_deg=[0.0, 0.0, 0.0]")
    with pytest.raises(PoseInfeasible,
                       match=r"scene\.init_translation_m / scene\.init_rotation_deg"):
        build_scene(cfg)


def test_config_relative_path_and_emc(tmp_path, monkeypatch):
    """A relative robot.urdf in a file is the file's folder's; robot.eMc (m + theta-u deg)
    on link_c gives the camera link's pose."""
    (tmp_path / "cfg").mkdir()
    (tmp_path / "cfg" / "gantry.urdf").write_text(GANTRY.read_text())
    M = np.array(TOOL_CCMOP_EMC)
    tu = np.degrees(so3_log(M[:3, :3]))
    e = ", ".join(repr(float(x)) for x in (*M[:3, 3], *tu))
    (tmp_path / "cfg" / "run.toml").write_text(
        f'[robot]\nname = "urdf"\nurdf = "gantry.urdf"\ncamera_frame = "link_c"\n'
        f"eMc = [{e}]\n")
    monkeypatch.chdir(tmp_path)
    cfg = load(Path("cfg") / "run.toml", profile="paper")
    assert Path(cfg["robot"]["urdf"]) == (tmp_path / "cfg" / "gantry.urdf").resolve()
    scene = build_scene(cfg)
    ref = make_robot("urdf", urdf_path="package:afma6.urdf", camera_frame="camera")
    q = np.array([0.1, -0.2, 0.3, 0.4, 0.5, -0.6])
    assert np.abs(scene.robot.camera_pose(q) - ref.camera_pose(q)).max() < 1e-12
    assert np.abs(scene.robot.camera_jacobian(q) - ref.camera_jacobian(q)).max() < 1e-12
    assert np.abs(pose_from_tu(M[:3, 3], so3_log(M[:3, :3])) - M).max() < 1e-12


def test_gantry_urdf_velocity_limits_saturate_the_command(gantry_scenes):
    """With its URDF velocity limits (0.2 m/s, 0.7 rad/s) the default start is scaled into
    them: the applied command never exceeds them and the saturations are counted."""
    cfg, scene = gantry_scenes
    cfg = load(None, base=cfg, overrides=['sensing.mode="ideal"'], profile="paper")
    r = simulate(cfg, scene=scene)
    vmax = scene.robot.velocity_limits()
    qd = np.stack([r.trace[f"qd{j}"] for j in range(6)], axis=1)
    assert np.all(np.abs(qd) <= vmax * (1 + 1e-12))
    assert r.summary["velocity_saturations"] > 0
