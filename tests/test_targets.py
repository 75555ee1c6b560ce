"""Targets of N >= 3 points (square, rectangle, any points, coplanar or not) end to end.

Poses. The closed loops are run from two initial poses (``c*Mc0``, in the desired camera
frame), chosen by measurement so that cases 0 and 1 both converge (nu < 1 % of nu0) on the
free camera and on the gantry, within 30 s: the paper's default pose (``t = (-0.1, -0.1,
-0.15)`` m, ``theta u = (10, 10, 110)`` deg) for the 6- and 8-point targets, and a milder one
(``t = (-0.05, -0.05, -0.1)`` m, ``theta u = (5, 5, 60)`` deg) for the triangle, the
rectangle and the non-coplanar target (from the default pose, law (9) with 3 points falls in
a local minimum / leaves the image: the P3P ambiguity; from the milder one the 6- and 8-point
case-1 runs leave the image during the active phase 2 with the paper's gains). Every run
stops at ``run.stop_nu`` (0.9 % of nu0), so the file stays short.
"""

from __future__ import annotations

import importlib.util
import tomllib
from dataclasses import dataclass

import numpy as np
import pytest

from vsasfm.campaign.plan import pose_infeasibility
from vsasfm.cli import main
from vsasfm.geometry import pose_from_tu
from vsasfm.robots import Afma6
from vsasfm.robots.ik import dls_ik
from vsasfm.sim.config import ConfigError, defaults, load, merge, to_toml, typed
from vsasfm.sim.scene import PoseInfeasible, build_scene, square_points, target_points
from vsasfm.sim.simulator import simulate

DEFAULT_POSE = ("[-0.1, -0.1, -0.15]", "[10.0, 10.0, 110.0]")
MILD_POSE = ("[-0.05, -0.05, -0.1]", "[5.0, 5.0, 60.0]")


def _ring(n: int, radii: list[float], phase_deg: float) -> list[list[float]]:
    a = np.radians(np.arange(n) * 360.0 / n + phase_deg)
    r = np.resize(np.asarray(radii), n)
    return [[round(float(x), 6), round(float(y), 6), 0.0]
            for x, y in zip(r * np.cos(a), r * np.sin(a), strict=True)]


TRIANGLE = _ring(3, [0.13], 90.0)
HEXAGON = _ring(6, [0.12], 15.0)
OCTAGON = _ring(8, [0.13, 0.09], 10.0)  # a star: two radii, not a regular polygon
NON_COPLANAR = [[-0.12, -0.12, 0.02], [0.12, -0.12, -0.03], [0.12, 0.12, 0.04],
                [-0.12, 0.12, -0.05]]

TARGETS = {
    "n3": (['scene.target="points"', f"scene.points_m={TRIANGLE}"], MILD_POSE),
    "n6": (['scene.target="points"', f"scene.points_m={HEXAGON}"], DEFAULT_POSE),
    "n8": (['scene.target="points"', f"scene.points_m={OCTAGON}"], DEFAULT_POSE),
    "rectangle": (['scene.target="rectangle"', "scene.size_m=[0.3, 0.2]"], MILD_POSE),
    "non_coplanar": (['scene.target="points"', f"scene.points_m={NON_COPLANAR}"], MILD_POSE),
}


def _cfg(target: str, *extra: str) -> dict:
    keys, (t, r) = TARGETS[target]
    return load(overrides=[*keys, f"scene.init_translation_m={t}",
                           f"scene.init_rotation_deg={r}", 'sensing.mode="ideal"', *extra],
                               profile="paper")


# ----------------------------------------------------------------------------- geometry
def test_square_points_are_todays_bit_for_bit() -> None:
    today = np.array([[-0.125, -0.125, 0.0], [0.125, -0.125, 0.0], [0.125, 0.125, 0.0],
                      [-0.125, 0.125, 0.0]])
    cfg = load(profile="paper")
    assert cfg["scene"]["target"] == "square"
    assert np.array_equal(target_points(typed(cfg).scene), today)
    assert np.array_equal(build_scene(cfg).points_o, square_points(0.25))


def test_rectangle_points_order_matches_the_square() -> None:
    P = target_points(typed(_cfg("rectangle")).scene)
    np.testing.assert_array_equal(P, [[-0.15, -0.1, 0], [0.15, -0.1, 0], [0.15, 0.1, 0],
                                      [-0.15, 0.1, 0]])


def _run_to_stop(cfg: dict):
    """Simulate, stopping at 0.9 % of nu0: ``(result, scene, nu0)``."""
    sc = build_scene(cfg)
    nu0 = float(np.linalg.norm(sc.features(sc.wMc0)[0] - sc.s_star))
    cfg["run"]["stop_nu"] = 0.009 * nu0
    return simulate(cfg, scene=sc), sc, nu0


@pytest.mark.parametrize("target", list(TARGETS))
@pytest.mark.parametrize("robot", ["free", "gantry"])
@pytest.mark.parametrize("case", ["case0", "case1"])
def test_cases_0_and_1_converge(target: str, robot: str, case: str) -> None:
    if (target, robot, case) == KNOWN_GUARD_REGRESSION:
        _known_guard_regression()
        return
    cfg = _cfg(target, f'robot.name="{robot}"', f'run.case="{case}"', "run.duration_s=30")
    r, sc, nu0 = _run_to_stop(cfg)
    assert sc.points_o.shape[0] == {"n3": 3, "n6": 6, "n8": 8}.get(target, 4)
    nu = r.trace["nu"]
    assert nu[0] == pytest.approx(nu0, rel=1e-9)
    assert r.summary["end_reason"] == "converged", r.summary
    assert nu[-1] < 0.01 * nu[0]


#: The one start the singularity guard of (10) (on by default, ``gains.mu_guard = 2``) makes
#: worse (docs/near_goal.md): ``mu`` passes 4 at 1.75 s, the hand-over latches (9) while the
#: camera moves fast and the points leave the image at 3.85 s. Without the guard, or with the
#: estimation-aware switch, it converges.
KNOWN_GUARD_REGRESSION = ("non_coplanar", "gantry", "case1")


def _known_guard_regression() -> None:
    base = ['robot.name="gantry"', 'run.case="case1"', "run.duration_s=30"]
    ends = {}
    for extra in ([], ["gains.mu_guard=0.0"], ["switching.estimation_aware=true"]):
        r = _run_to_stop(_cfg("non_coplanar", *base, *extra))[0]
        ends[" ".join(extra) or "default"] = (r.summary["end_reason"],
                                              r.summary["singular_switches"])
    assert ends["default"] == ("feature_out_of_image", 1), ends
    assert ends["gains.mu_guard=0.0"] == ("converged", 0), ends
    assert ends["switching.estimation_aware=true"][0] == "converged", ends


# ----------------------------------------------------------------------------- errors
_PTS = 'scene.target="points"'


@pytest.mark.parametrize("overrides, match", [
    ([_PTS, "scene.points_m=[[0, 0, 0], [0.1, 0, 0]]"], r"N >= 3"),
    ([_PTS, "scene.points_m=[[0, 0, 0], [0.1, 0, 0], [0, 0.1, nan]]"], r"points_m\[2\].*finite"),
    ([_PTS, "scene.points_m=[[0, 0, 0], [0.1, 0, 0], [0, 0.1, inf]]"], r"finite"),
    ([_PTS, "scene.points_m=[[0, 0, 0], [0.1, 0, 0], [0.1, 0.0005, 0]]"], r"coincide"),
    ([_PTS, "scene.points_m=[[0, 0, 0], [0.1, 0.1, 0], [0.2, 0.2, 0.0], [-0.1, -0.1, 0]]"],
     r"collinear"),
    ([_PTS, "scene.points_m=[[0, 0, 0], [0.1, 0, 0], [0, 0.1]]"], r"points_m\[2\].*3 numbers"),
    ([_PTS, "scene.points_m=3.0"], r"scene.points_m"),
    ([_PTS], r"scene.points_m: required by scene.target='points'"),
    (['scene.target="rectangle"'], r"scene.size_m: required by scene.target='rectangle'"),
    (['scene.target="rectangle"', "scene.size_m=[0.3, -0.2]"], r"scene.size_m.*positive"),
    (['scene.target="rectangle"', "scene.size_m=[0.3]"], r"scene.size_m.*2 numbers"),
    (['scene.target="triangle"'], r"scene.target.*'square', 'rectangle', 'points'"),
    (["scene.points_m=[[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0]]"],
     r"scene.points_m: goes with scene.target='points', not with scene.target='square'"),
    (["scene.size_m=[0.3, 0.2]"], r"scene.size_m: goes with scene.target='rectangle'"),
    (['scene.target="rectangle"', "scene.size_m=[0.3, 0.2]", "scene.side_m=0.3"],
     r"scene.side_m: goes with scene.target='square'"),
    ([_PTS, "scene.points_m=[[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0]]", "scene.size_m=[0.3, 0.2]"],
     r"scene.size_m: goes with scene.target='rectangle'"),
])
def test_config_errors(overrides: list[str], match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        load(overrides=overrides, profile="paper")


@pytest.mark.parametrize("overrides, match", [
    # a point 0.6 m behind the board's plane towards the camera at z* = 0.5: behind it
    ([_PTS, "scene.points_m=[[0, 0, 0], [0.1, 0, 0], [0, 0.1, -0.6]]"],
     r"behind the camera at the desired pose"),
    (['scene.target="rectangle"', "scene.size_m=[0.3, 1.0]"],
     r"scene.size_m / scene.z_star_m.*outside the image at the desired pose"),
    ([_PTS, f"scene.points_m={TRIANGLE}", "sensing.width=200", "sensing.u0=99.5"],
     r"outside the image at the desired pose"),
    (["scene.init_translation_m=[0, 0, 0.6]"], r"not reachable"),
])
def test_desired_pose_must_see_the_target(overrides: list[str], match: str) -> None:
    cfg = load(overrides=overrides, profile="paper")
    with pytest.raises(PoseInfeasible, match=match):
        build_scene(cfg)


def test_p3p_singular_desired_pose_is_a_config_error() -> None:
    # a right triangle with its right angle under the camera: the optical centre projects
    # onto the circumcircle of the 3 points, L_s is singular (rank 5) at the desired pose
    cfg = load(overrides=[_PTS, "scene.points_m=[[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0]]"],
        profile="paper")
    with pytest.raises(ConfigError, match=r"scene.points_m: the interaction matrix.*singular"):
        build_scene(cfg)


def test_initial_point_behind_the_camera(tmp_path) -> None:
    cfg = load(overrides=['robot.name="free"', "scene.init_translation_m=[0, 0, 0.6]",
                          "scene.init_rotation_deg=[0, 0, 0]"], profile="paper")
    with pytest.raises(PoseInfeasible, match="behind the initial camera") as exc:
        build_scene(cfg)
    assert (exc.value.pose, exc.value.reason) == ("initial", "behind_camera")
    assert pose_infeasibility(cfg) == "behind_camera"
    # an initial pose out of the image is a run that ends at once (not a config error), and a
    # campaign redraws it: the same test, through visibility_issue
    cfg = load(overrides=["sensing.margin_px=150.0"], profile="paper")
    build_scene(cfg)
    assert pose_infeasibility(cfg) == "out_of_image"
    assert pose_infeasibility(load(profile="paper")) is None


def test_collinear_config_exits_2_in_the_cli(tmp_path) -> None:
    p = tmp_path / "c.toml"
    p.write_text('[scene]\ntarget = "points"\npoints_m = [[0, 0, 0], [0.1, 0, 0], [0.2, 0, 0]]\n')
    assert main(["run", str(p), "--out", str(tmp_path / "out")]) == 2


# ----------------------------------------------------------------------------- to_toml
@pytest.mark.parametrize("target", ["n8", "rectangle", "non_coplanar"])
def test_resolved_config_rebuilds_the_same_points(target: str) -> None:
    cfg = _cfg(target)
    text = to_toml(cfg)
    back = merge(defaults("paper"), tomllib.loads(text))
    assert back == cfg
    np.testing.assert_array_equal(build_scene(back).points_o, build_scene(cfg).points_o)
    assert to_toml(load(profile="paper")).count("points_m = []") == 1


# ----------------------------------------------------------------------------- robots
@dataclass(frozen=True)
class MyGantry:
    """A user's robot: the protocol only (no inverse_kinematics), delegating to an Afma6."""

    name: str = "my_gantry"
    n_dof: int = 6
    nq: int = 6
    home: tuple[float, ...] | None = None

    def _a(self) -> Afma6:
        return Afma6()

    def camera_pose(self, q):  # type: ignore[no-untyped-def]
        return self._a().camera_pose(q)

    def camera_jacobian(self, q):  # type: ignore[no-untyped-def]
        return self._a().camera_jacobian(q)

    def camera_jacobian_dot(self, q, q_dot):  # type: ignore[no-untyped-def]
        return self._a().camera_jacobian_dot(q, q_dot)

    def integrate(self, q, q_dot, dt):  # type: ignore[no-untyped-def]
        return self._a().integrate(q, q_dot, dt)

    def joint_limits(self):  # type: ignore[no-untyped-def]
        return self._a().joint_limits()

    def limits_violated(self, q):  # type: ignore[no-untyped-def]
        return self._a().limits_violated(q)


class MyGantryWithHome(MyGantry):
    def default_q(self) -> np.ndarray:
        return np.array([0.0, -0.1, 0.4, 0.0, 0.15, 0.0])


def test_dls_ik_matches_the_afma6_closed_form() -> None:
    a = Afma6()
    seed = np.array([0.0, -0.1, 0.4, 0.0, 0.15, 0.0])
    rng = np.random.default_rng(3)
    n = 0
    while n < 5:
        q_true = seed + rng.uniform(-0.3, 0.3, 6)
        wMc = a.camera_pose(q_true)
        if a.limits_violated(q_true):  # reachable only across a limit: both refuse it
            with pytest.raises(ValueError):
                a.inverse_kinematics(wMc, seed)
            with pytest.raises(ValueError, match="joint limit"):
                dls_ik(a, wMc, seed)
            continue
        n += 1
        q = dls_ik(a, wMc, seed)
        np.testing.assert_allclose(q, a.inverse_kinematics(wMc, seed), atol=1e-8)
        np.testing.assert_allclose(a.camera_pose(q), wMc, atol=1e-10)
    with pytest.raises(ValueError, match="did not converge"):
        far = a.camera_pose(seed)
        far[:3, 3] += [0.0, 0.0, 5.0]
        dls_ik(a, far, seed, max_iter=50)


def test_build_scene_with_a_users_robot() -> None:
    cfg = load(profile="paper")
    ref = build_scene(cfg)  # gantry through the config: closed-form IK
    sc = build_scene(cfg, robot=MyGantry())  # home from scene.home_q (length 6)
    assert sc.robot.name == "my_gantry"
    np.testing.assert_array_equal(sc.q_star, ref.q_star)
    np.testing.assert_allclose(sc.q0, ref.q0, atol=1e-8)
    np.testing.assert_allclose(sc.s_star, ref.s_star, atol=0)
    sc2 = build_scene(load(overrides=["scene.home_q=[0, 0, 0, 0, 0, 0]"], profile="paper"),
                      robot=MyGantryWithHome())  # default_q() wins over scene.home_q
    np.testing.assert_array_equal(sc2.q_star, MyGantryWithHome().default_q())


def test_users_robot_without_a_home_is_a_config_error() -> None:
    @dataclass(frozen=True)
    class Seven(MyGantry):
        nq: int = 7

    with pytest.raises(ConfigError,
                       match=r"scene.home_q: has 6 values but robot .* has 7 active joints"):
        build_scene(load(profile="paper"), robot=Seven())
    with pytest.raises(TypeError, match="protocol"):
        build_scene(load(profile="paper"), robot=object())  # type: ignore[arg-type]


# ----------------------------------------------------------------------------- images
_vision = pytest.mark.skipif(
    importlib.util.find_spec("mujoco") is None or importlib.util.find_spec("cv2") is None,
    reason="vision extra (mujoco, opencv-python-headless) not installed")


@pytest.mark.slow
@_vision
def test_image_sensing_tracks_six_dots() -> None:
    cfg = _cfg("n6", 'sensing.mode="image"', "sensing.noise_px=0.0", 'run.case="case1"',
               "run.duration_s=1.0")
    r = simulate(cfg)
    assert r.summary["end_reason"] == "completed", r.summary
    assert r.summary["frames"] == 31
    assert r.summary["centroid_err_max_px"] < 0.3
    assert "x5" in r.trace and "xm5" in r.trace


@_vision
def test_renderer_draws_a_non_coplanar_target() -> None:
    from vsasfm.sim.simulator import intrinsics_of
    from vsasfm.vision.render import TargetRenderer
    from vsasfm.vision.tracker import DotTracker

    cfg = _cfg("non_coplanar")
    sc = build_scene(cfg)
    with TargetRenderer(intrinsics_of(cfg), sc.wMo, points_o=sc.points_o) as rnd:
        assert 'pos="0 0 0.04505"' in rnd.mjcf  # board moved behind the furthest dot
        wMc = sc.wMc_star @ pose_from_tu([0.0, 0.0, -0.05], np.radians([0.0, 0.0, 10.0]))
        img = rnd.render(wMc)
        uv = DotTracker(4).initialize(img, rnd.project_centers(wMc))
        np.testing.assert_allclose(uv, rnd.expected_centroids(wMc), atol=0.05)
    with pytest.raises(ValueError, match="overlap"):
        TargetRenderer(intrinsics_of(cfg), sc.wMo,
                       points_o=[[0, 0, 0], [0.03, 0, 0], [0, 0.1, 0]])
