"""Run configuration: a typed schema, TOML loading, ``--set key=value`` overrides, validation.

A configuration is a nested mapping ``section -> key -> value``. Every key is declared in
:data:`SCHEMA` with its type, its allowed range or values and its default, so a bad
configuration fails with a :class:`ConfigError` that names the key and what is allowed,
before anything runs or is written.
"""

from __future__ import annotations

import copy
import math
import re
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, fields
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

from ..control.gains import ACTIVE_STRATEGY_NAMES, ActiveTerm, EstimationAwareSwitch, Gains
from ..control.limits import JointLimitAvoidance
from ..errors import ConfigError  # re-exported: the leaf module owns it
from ..estimation.observer import ActiveSfMObserver, HMode, Integrator
from ..vision.intrinsics import min_focal_px
from ..vision.tags import TAG36H11_COUNT
from .profiles import DEFAULT_PROFILE, PROFILES, apply_profile, profile_value, rebase
from .target_defaults import keep_target, retarget, target_held
from .types import CASES  # the one case registry


@dataclass(frozen=True)
class Key:
    type: type | tuple[type, ...]
    default: Any
    doc: str
    check: Callable[[Any], bool] | None = None
    allowed: str = ""
    length: int | None = None  # for lists of floats; with ``item_length``: None (any)
    item_length: int | None = None  # for lists of vectors: the length of each vector
    empty_ok: bool = False  # the empty list stands for "not set" (a key of another target)
    unit: str = ""  # physical unit; "" = inferred (vsasfm.sim.reference.key_unit)
    ints: bool = False  # a list of integers (not floats)
    strings: bool = False  # a list of strings (not floats)


def _pos(x: Any) -> bool:
    return x > 0


def _nonneg(x: Any) -> bool:
    return x >= 0


def _choice(*vals: str) -> tuple[Callable[[Any], bool], str]:
    return (lambda x: x in vals), "one of " + ", ".join(repr(v) for v in vals)



_robot_chk, _robot_allowed = _choice("gantry", "free", "urdf")
_mode_chk, _mode_allowed = _choice("ideal", "camera", "image")
_case_chk, _case_allowed = _choice(*CASES)
_hm_chk, _hm_allowed = _choice("critical", "constant")
_int_chk, _int_allowed = _choice("euler", "rk4")
_vf_chk, _vf_allowed = _choice("commanded", "measured")
_plant_chk, _plant_allowed = _choice("kinematic", "mujoco")
TARGETS = ("square", "rectangle", "points", "apriltag", "sphere", "cylinder")
_target_chk, _target_allowed = _choice(*TARGETS)
#: Which geometry key goes with which ``scene.target``.
TARGET_KEYS = {"square": "side_m", "rectangle": "size_m", "points": "points_m",
               "apriltag": "tag_size_m", "sphere": "radius_m", "cylinder": "radius_m"}
#: The keys of the sphere and the cylinder (left at their defaults by the other targets).
PRIMITIVE_KEYS = {"sphere": ("radius_m",), "cylinder": ("radius_m", "axis_length_m")}
#: The keys an AprilTag target reads besides ``scene.tag_size_m`` (left at their defaults by
#: the other targets).
TAG_KEYS = ("tag_size_m", "tag_ids", "tag_spacing_m")
#: Two target points closer than this (m) are coincident; a target whose points all lie
#: within this distance of one line is collinear.
POINT_TOL_M = 1e-3


_TOPIC = re.compile(r"^~?(/[A-Za-z_][A-Za-z0-9_]*)+$"
                    r"|^[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*$")
_topic_chk = ((lambda x: bool(_TOPIC.match(x))),
              "a ROS 2 topic name: /a/b, a/b or ~/a (letters, digits, underscores)")
_ros_name_chk = ((lambda x: bool(re.match(r"^[A-Za-z_][A-Za-z0-9_]*$", x))),
                 "a ROS 2 node name (letters, digits, underscores)")


def _accel_chk(v: Any) -> bool:
    if isinstance(v, str):
        return v in ("saturate", "off")
    vals = v.values() if isinstance(v, dict) else v
    return 1 <= len(vals) <= 64 and all(x > 0 for x in vals)


def _locked_chk(v: Any) -> bool:
    return len(v) <= 64


def _all_pos(v: list[float]) -> bool:
    return all(x > 0 for x in v)


def _all_within(bound: float) -> Callable[[Any], bool]:
    return lambda v: all(abs(x) <= bound for x in v)


def _range(lo: float, hi: float, lo_open: bool = False) -> tuple[Callable[[Any], bool], str]:
    """``lo <= x <= hi`` (``lo < x`` with ``lo_open``): a bound that keeps memory and time
    finite (the limit is in the message)."""
    if lo_open:
        return (lambda x: lo < x <= hi), f"> {lo} and <= {hi}"
    return (lambda x: lo <= x <= hi), f">= {lo} and <= {hi}"


#: The most control ticks of one run (``run.duration_s * run.control_hz``): the trace of a
#: run is held in memory (about 0.5 kB a tick), the paper keeps twelve; 2e6 ticks is
#: 33 min at 1 kHz, about 1 GB of trace.
MAX_TICKS = 2_000_000
#: The largest integer a configuration key takes (a signed 64-bit integer).
MAX_INT = 2**63 - 1
#: The most points of a ``points`` target.
MAX_POINTS = 64
#: The smallest initial depth estimate (m): its inverse, squared and summed over the points,
#: stays a finite number (a prior of 1e-300 m made the depth error infinite at t = 0).
MIN_DEPTH_M = 1e-6


def _field_defaults(cls: type) -> Any:
    """The defaults of a parameter dataclass, read off its fields: no instance is made (the
    observer packs itself for the compiled core when made, and this module loads no
    numba)."""
    return SimpleNamespace(**{f.name: f.default for f in fields(cls)})


#: The defaults of the gains, observer and joint-limit keys are the library's own (one
#: source: the dataclasses the simulator builds from this configuration; a test compares
#: every key).
_G = _field_defaults(Gains)
_ACT = _field_defaults(ActiveTerm)
_EAS = _field_defaults(EstimationAwareSwitch)
_OBS = _field_defaults(ActiveSfMObserver)
_JL = _field_defaults(JointLimitAvoidance)

SCHEMA: dict[str, dict[str, Key]] = {
    "run": {
        "case": Key(str, "case1", "which controller/depth combination ([P] Sec. IV)",
                    _case_chk, _case_allowed),
        "duration_s": Key(float, 30.0, "simulated time (s)", _pos, "> 0"),
        "control_hz": Key(int, 1000, "controller and observer rate (Hz)", *_range(1, 100_000)),
        "command_hz": Key(int, 100, "rate of the velocity commands to the robot (Hz); "
                          "must divide control_hz", _pos, "> 0"),
        "log_hz": Key(int, 100, "rate of the rows written to trace.csv (Hz); "
                      "must divide control_hz", _pos, "> 0"),
        "seed": Key(int, 0, "seed of every random draw (pixel noise, ...)", _nonneg, ">= 0"),
        "velocity_feedback": Key(str, "commanded", "velocity used by the law",
                                 _vf_chk, _vf_allowed),
        "stop_nu": Key(float, 0.0, "end the run early once nu stays below this (0: never)",
                       _nonneg, ">= 0"),
        "engine": Key(str, "fast", "fast: fused numba loop when eligible (kinematic plant, "
                      "ideal/camera sensing); reference: the NumPy loop",
                      *_choice("fast", "reference")),
        "profile": Key(str, "paper", "the defaults of the keys a configuration leaves out "
                       "(vsasfm.sim.profiles): robust = the strategy that converges best "
                       "from wide starts (the default of vsasfm run, sweep, record and "
                       "ServoLoop); paper = [P]'s strategy as printed (vsasfm paper)",
                       *_choice(*PROFILES)),
    },
    "robot": {
        "name": Key(str, "gantry", "robot carrying the camera", _robot_chk, _robot_allowed),
        "plant": Key(str, "kinematic", "plant simulating the robot", _plant_chk,
                     _plant_allowed),
        "urdf": Key(str, "", "URDF file of the arm (name = 'urdf'): 'package:NAME.urdf' for "
                    "a shipped one, or a path (relative: to the configuration file's folder, "
                    "to the current directory in --set)", allowed="'' or a URDF path"),
        "camera_frame": Key(str, "", "link or frame of the URDF carrying the camera "
                            "(name = 'urdf')", allowed="'' or a frame name"),
        "eMc": Key(list, [0.0] * 6, "camera pose in camera_frame (name = 'urdf'): "
                   "translation (m) + theta-u (deg)", allowed="a list of 6 numbers", length=6),
        "velocity_limits": Key(str, "saturate", "a command beyond a joint's velocity limit "
                               "(robots that have them, e.g. from a URDF): saturate = scaled "
                               "uniformly and counted in the summary; strict = the run ends "
                               "with velocity_limit; off = limits ignored",
                               *_choice("saturate", "strict", "off")),
        "acceleration_limits": Key((str, list, dict), "saturate", "a joint acceleration "
                                   "beyond a joint's acceleration limit (the gantry's, an "
                                   "arm's, see README 'Joint limits'): saturate = q_ddot "
                                   "scaled uniformly and counted in the summary; off = "
                                   "ignored; a URDF arm also takes the limits themselves "
                                   "(rad/s^2, m/s^2; saturated): a list of one value per "
                                   "active joint, or a table by joint name (the others: "
                                   "Franka's datasheet for panda_joint1..7, else 10 rad/s^2 "
                                   "and 2 m/s^2)", _accel_chk,
                                   "'saturate', 'off', a list of numbers > 0 or a table "
                                   "{joint = number > 0} (name = 'urdf')"),
        "locked_joints": Key(dict, {}, "joints of the URDF held fixed, {joint = value} (m, "
                             "rad; name = 'urdf'), besides those that do not move "
                             "camera_frame (fingers, other branches: locked at 0 clipped "
                             "into their range)", _locked_chk,
                             "a table {joint = number}, at most 64 joints"),
        "package_dirs": Key(list, [], "folders searched for the URDF's package:// files "
                            "(name = 'urdf'; then ROS_PACKAGE_PATH, AMENT_PREFIX_PATH's "
                            "share folders and the folders above the URDF; relative: to the "
                            "configuration file's folder)", None, "a list of folder paths",
                            -1, empty_ok=True, strings=True),
        "meshes": Key(bool, True, "robot.plant = 'mujoco' on a URDF arm: load the URDF's "
                      "meshes (package:// resolved; a missing one is an error); false: the "
                      "kinematic tree with the URDF's primitive shapes only",
                      allowed="true or false"),
    },
    "scene": {
        "target": Key(str, "square", "target geometry: square (scene.side_m, [P] Sec. IV), "
                      "rectangle (scene.size_m), points (scene.points_m) or apriltag (the "
                      "corners of AprilTag 36h11 tags: scene.tag_size_m, scene.tag_ids, "
                      "scene.tag_spacing_m; rendered and detected with sensing.mode = "
                      "'image'), sphere (scene.radius_m) or cylinder (scene.radius_m, "
                      "scene.axis_length_m): see docs/features.md",
                      _target_chk, _target_allowed),
        "side_m": Key(float, 0.25, "side of the square target (m); target = 'square'",
                      _pos, "> 0"),
        "size_m": Key(list, [], "[width, height] of the rectangular target (m), along the "
                      "target frame's x and y; target = 'rectangle'", _all_pos,
                      "[] or 2 positive floats", 2, empty_ok=True),
        "points_m": Key(list, [], "target points [[x, y, z], ...] in the target frame (m): "
                        "N >= 3, not collinear; the target frame's z axis points away from "
                        "the camera at the desired pose, the board is its plane z = 0; "
                        "target = 'points'", None, "[] or a list of N >= 3 [x, y, z]", None,
                        3, empty_ok=True),
        "tag_size_m": Key(float, 0.25, "side of each AprilTag (36h11) of the target (m): its "
                          "black border square, outer edge to outer edge (the corners OpenCV "
                          "returns; the white quiet zone is outside it); target = 'apriltag' "
                          "(0.25: one tag's corners are [P]'s square)", _pos, "> 0"),
        "tag_ids": Key(list, [0], "AprilTag 36h11 ids of the target, target = 'apriltag': one "
                       "id = one tag (4 points), k ids = a board of k tags (4k points, tag j "
                       "gives points 4j..4j+3 in OpenCV's corner order: top-left, top-right, "
                       "bottom-right, bottom-left of the marker), laid out row-major on a grid "
                       "of ceil(sqrt(k)) columns centred on the target frame's origin",
                       None, f"1 to 64 distinct integers in 0..{TAG36H11_COUNT - 1}", -1,
                       ints=True),
        "tag_spacing_m": Key(float, 0.0, "gap between the black borders of neighbouring tags "
                             "of a board (m); 0: tag_size_m / 4 (2 cells, the smallest "
                             "allowed); target = 'apriltag'", _nonneg, ">= 0"),
        "radius_m": Key(float, 0.1, "radius of the sphere or the cylinder (m); target = "
                        "'sphere' or 'cylinder'", lambda x: x >= MIN_DEPTH_M,
                        f">= {MIN_DEPTH_M:g}"),
        "axis_length_m": Key(float, 0.6, "length of the cylinder (m), along the target "
                             "frame's x axis; target = 'cylinder'", _pos, "> 0"),
        "projection": Key(str, "auto", "projection of the features: auto = planar for the "
                          "point targets, spherical for the sphere and the cylinder; "
                          "spherical = the points of square/rectangle/points on the unit "
                          "sphere (s = P/|P|, chi = 1/|P|)",
                          *_choice("auto", "planar", "spherical")),
        "z_star_m": Key(float, 0.5, "depth of the target at the desired pose (m)", _pos, "> 0"),
        "init_translation_m": Key(list, [-0.1, -0.1, -0.15], "initial camera position in the "
                                  "desired camera frame (m)", _all_within(100.0),
                                  "3 floats, each |x| <= 100", 3),
        "init_rotation_deg": Key(list, [10.0, 10.0, 110.0], "initial camera rotation w.r.t. "
                                 "the desired camera frame, theta-u (deg)", _all_within(360.0),
                                 "3 floats, each |x| <= 360", 3),
        "home_q": Key(list, [0.0, -0.1, 0.4, 0.0, 0.15, 0.0], "robot configuration at the "
                      "desired pose (m, rad), one value per joint (the gantry: the camera "
                      "looks along (0, -sin q4, cos q4) of the base frame, with room to "
                      "retreat inside the joint limits; a URDF arm: its nq joints)", None,
                      "1 to 64 floats", -1),
        "z_hat0_m": Key(float, 0.2, "initial depth estimate of every point (m)",
                        lambda x: x >= MIN_DEPTH_M, f">= {MIN_DEPTH_M:g}"),
    },
    "sensing": {
        "mode": Key(str, "camera", "ideal: exact features every tick; camera: projected "
                    "at fps with noise and latency; image: rendered and tracked",
                    _mode_chk, _mode_allowed),
        "fps": Key(float, 30.0, "camera frame rate (Hz); <= run.control_hz",
                   *_range(0.01, 100_000)),
        "noise_px": Key(float, 0.25, "std of the pixel noise (px)", *_range(0, 16_384)),
        "latency_ms": Key(float, 10.0, "measurement latency (ms), rounded to ticks",
                          *_range(0, 60_000)),
        "width": Key(int, 640, "image width (px)", *_range(1, 16_384)),
        "height": Key(int, 480, "image height (px)", *_range(1, 16_384)),
        "px": Key(float, 600.0, "focal length (px)", lambda x: x >= 1.0, ">= 1"),
        "py": Key(float, 600.0, "focal length (px)", lambda x: x >= 1.0, ">= 1"),
        "u0": Key(float, 319.5, "principal point (px)"),
        "v0": Key(float, 239.5, "principal point (px)"),
        "margin_px": Key(float, 0.0, "a feature closer than this to the border is lost",
                         _nonneg, ">= 0"),
        "image_noise": Key(float, 0.0, "std of the grey-level noise of rendered images "
                           "(0-255 scale)", *_range(0, 255)),
        "blur_px": Key(float, 0.0, "Gaussian blur sigma of rendered images (px)",
                       *_range(0, 16_384)),
        "calibration": Key(str, "", "camera calibration file with lens distortion (OpenCV "
                           "FileStorage YAML/XML or ROS camera_info YAML: intrinsics + "
                           "k1, k2, p1, p2, k3; docs/lens.md): 'package:NAME' for a shipped "
                           "one (configs/calibration/), or a path (relative: to the "
                           "configuration file's folder, to the current directory in --set); "
                           "its intrinsics replace sensing.width ... v0, which must then be "
                           "left at their defaults or agree; '' = the distortion-free pinhole "
                           "camera of sensing.width ... v0",
                           allowed="'' or a calibration file path"),
        "undistort": Key(bool, True, "with sensing.calibration: undistort the measured points "
                         "(OpenCV's undistortPoints, the kernels' undistort_pt) before the "
                         "loop; false feeds the loop the distorted points as if pinhole",
                         allowed="true or false"),
    },
    "gains": {
        "k_p": Key(float, _G.k_p, "proportional gain of (9), (10)", _pos, "> 0", unit="1/s^2"),
        "k_v": Key(float, _G.k_v, "derivative gain of (9), (10)", _pos, "> 0", unit="1/s"),
        "k_d1": Key(float, _G.k_d1, "null-space damping of (11)", _pos, "> 0", unit="1/s"),
        "k_d2": Key(float, _G.k_d2, "alignment gain of (15)", _pos, "> 0"),
        "k_sigma": Key(float, _G.k_sigma, "active-term gain of (8)", _nonneg, ">= 0"),
        "nu_T": Key(float, _G.nu_T, "phase 1 -> 2 threshold", _pos, "> 0"),
        "nu_bar_T": Key(float, _G.nu_bar_T, "upper switching value of lambda", _pos, "> 0"),
        "delta_T": Key(float, _G.delta_T, "phase 2 -> 3 threshold on delta^T delta", _pos, "> 0"),
        "mu_guard": Key(float, _G.mu_guard, "singularity guard of (10) (not in the paper): "
                        "hand-over to (9) starts when mu = |J_nu^+ b| / |q_ddot_(9)| exceeds "
                        "this (the paper's runs stay below 1.33, so they are unchanged); 0 "
                        "disables it (the paper's strategy as printed, docs/near_goal.md)",
                        _nonneg, ">= 0"),
        "mu_guard_width": Key(float, _G.mu_guard_width,
                              "singularity guard of (10): hand-over complete "
                              "(then phase 3) at mu = mu_guard + mu_guard_width", _pos, "> 0"),
        "mu_guard_latch": Key(float, _G.mu_guard_latch,
                              "singularity guard of (10): phase 3 is latched once "
                              "mu reaches this (with the command already (9)); 0: at "
                              "mu_guard + mu_guard_width; larger: the hand-over stays "
                              "reversible below it (> 1e12: never latched)", _nonneg, ">= 0"),
    },
    "active": {
        "strategy": Key(str, _ACT.strategy,
                        "the active term of r in (11): paper = [P] Eq. (8); "
                        "normalized = the gradient of sigma^2 normalized (gains.k_sigma an "
                        "acceleration magnitude, m/s^2); constant_speed = |v| held at "
                        "active.speed_mps while its direction climbs sigma^2 (Spica & "
                        "Robuffo Giordano, CDC 2013; gains.k_sigma its turn rate, 1/s)",
                        *_choice(*ACTIVE_STRATEGY_NAMES)),
        "speed_mps": Key(float, _G.speed_mps, "constant_speed: the set translational speed of the "
                         "camera (m/s)", _pos, "> 0"),
        "speed_gain": Key(float, _G.speed_gain, "constant_speed: gain of the speed regulation "
                          "d|v|/dt = -speed_gain (|v| - speed_mps) (1/s)", _pos, "> 0"),
    },
    "switching": {
        "estimation_aware": Key(bool, _EAS.enabled,
                                "estimation-aware switch (not in the paper): "
                                "phase 1 and the active term are held until the observer "
                                "has had switching.excitation_efolds e-folds of excitation "
                                "(alpha int sigma^2 dt / N), whatever nu",
                                allowed="true or false"),
        "excitation_efolds": Key(float, _G.excitation_efolds,
                                 "estimation-aware switch: the excitation "
                                 "(e-folds of the estimation error) gathered before the "
                                 "paper's switching resumes", _pos, "> 0"),
        "excitation_fade": Key(float, _G.excitation_fade,
                               "estimation-aware switch: the gathering weight "
                               "fades from 1 to 0 over this fraction of excitation_efolds "
                               "beyond it", _pos, "> 0"),
        "fade_time_s": Key(float, _G.fade_time_s, "estimation-aware switch: once excitation_efolds "
                           "is reached, the gathering weight fades out within this time "
                           "(the excitation measure then advances at least at "
                           "excitation_efolds x excitation_fade / this)", _pos, "> 0",
                           unit="s"),
        "explore_nu": Key(float, _G.explore_nu,
                          "estimation-aware switch: its gathering phase (phase "
                          "0: the image centroid held at the desired one, the camera circling "
                          "at switching.explore_speed_mps) starts when nu <= this before the "
                          "excitation target; farther from the goal the task's own motion "
                          "excites the observer (phase 1 is only held)", _pos, "> 0"),
        "explore_speed_mps": Key(float, _G.explore_speed_mps,
                                 "estimation-aware switch: the speed of the "
                                 "gathering phase's circle (m/s)", _pos, "> 0", unit="m/s"),
        "explore_turn_rate": Key(float, _G.explore_turn_rate,
                                 "estimation-aware switch: the turn rate of the "
                                 "gathering law's circle (rad/s; its radius is "
                                 "switching.explore_speed_mps / this)", _pos, "> 0",
                                 unit="rad/s"),
        "centroid_bandwidth": Key(float, _G.centroid_bandwidth,
                                  "estimation-aware switch: the gathering law "
                                  "holds the image centroid at the desired one, critically "
                                  "damped at this bandwidth (rad/s)", _pos, "> 0",
                                  unit="rad/s"),
        "visibility_margin_px": Key(float, 0.0, "estimation-aware switch: the gathering "
                                    "law's circle slows as a point comes within 2x this of "
                                    "the image border, and stops within 1x (0: no margin)",
                                    _nonneg, ">= 0"),
        "explore_rate_fraction": Key(float, 0.0, "estimation-aware switch: its gathering "
                                     "phase starts only while the task's own motion excites "
                                     "the observer at less than this fraction of the "
                                     "gathering circle's rate (alpha explore_speed_mps^2); "
                                     "faster, phase 1 is held instead (0: whatever the rate)",
                                     _nonneg, ">= 0"),
    },
    "control": {
        "joint_limits": Key(str, "avoid", "joint-limit avoidance in the null space of (10) "
                            "(phases 1-2 of the three-phase strategy, robots with joint "
                            "limits): avoid = on, off = none (the paper's controller)",
                            *_choice("off", "avoid")),
        "jl_rho": Key(float, _JL.rho, "joint-limit avoidance: switches on at jl_rho x the joint "
                      "range from a limit (fraction; ViSP's rho)", lambda x: 0.0 < x < 0.5,
                      "0 < x < 0.5"),
        "jl_rho1": Key(float, _JL.rho1, "joint-limit avoidance: full strength from jl_rho1 x the "
                       "joint range from a limit on (fraction, < jl_rho)",
                       lambda x: 0.0 <= x < 0.5, "0 <= x < control.jl_rho"),
        "k_jl": Key(float, _JL.k_jl, "joint-limit avoidance: stiffness (1/s^2, acceleration per "
                    "m or rad of penetration)", _pos, "> 0"),
        "limits": Key(str, "none", "hard joint limits: none = law (9) as printed (the "
                      "velocity/acceleration limits by uniform scaling); qp = a QP per tick "
                      "(compiled, every engine and ServoLoop) keeping joint positions, "
                      "velocities and accelerations inside limits while following (9) as "
                      "closely as possible",
                      *_choice("none", "qp")),
        "qp_margin": Key(float, 0.01, "control.limits = 'qp': the position bounds are the "
                         "joint limits moved inwards by this fraction of each range",
                         lambda x: 0.0 <= x < 0.5, "0 <= x < 0.5"),
    },
    "observer": {
        "alpha": Key(float, _OBS.alpha, "gain alpha of (2)", _pos, "> 0"),
        "h_mode": Key(str, _OBS.h_mode, "choice of H", _hm_chk, _hm_allowed),
        "h_min": Key(float, _OBS.h_min, "floor of the critical H (1/s)", _pos, "> 0"),
        "h_const": Key(float, _OBS.h_const, "H when h_mode = constant (1/s)", _pos, "> 0"),
        "integrator": Key(str, _OBS.integrator, "discretization of (2)", _int_chk, _int_allowed),
    },
    # `vsasfm node` / `vsasfm sim-node` (vsasfm.ros2, the ros extra): read only by them
    "node": {
        "name": Key(str, "vsasfm", "ROS 2 node name (the ~/ of the topics below)",
                    *_ros_name_chk),
        "domain_id": Key(int, 0, "DDS domain (ROS_DOMAIN_ID)", *_range(0, 232)),
        "output": Key(str, "joints", "joints: joint velocities as std_msgs/Float64MultiArray "
                      "on command_topic (ros2_control's forward command controller); twist: "
                      "the camera twist as geometry_msgs/TwistStamped on twist_topic (MoveIt "
                      "Servo; robot.name = 'free')", *_choice("joints", "twist")),
        "command_hz": Key(int, 100, "rate of the published commands (Hz); must divide "
                          "run.control_hz", *_range(1, 1000)),
        "command_topic": Key(str, "/forward_velocity_controller/commands", "joint velocity "
                             "command topic (output = 'joints')", *_topic_chk),
        "twist_topic": Key(str, "/servo_node/delta_twist_cmds", "camera twist topic (output = "
                           "'twist')", *_topic_chk),
        "twist_frame": Key(str, "camera", "header.frame_id of the published twists"),
        "image_topic": Key(str, "/camera/image_raw", "sensor_msgs/Image topic", *_topic_chk),
        "compressed": Key(bool, False, "subscribe image_topic + '/compressed' "
                          "(sensor_msgs/CompressedImage, PNG or JPEG) instead",
                          allowed="true or false"),
        "camera_info_topic": Key(str, "/camera/camera_info", "sensor_msgs/CameraInfo topic",
                                 *_topic_chk),
        "camera_info": Key(str, "topic", "topic: the intrinsics and plumb_bob distortion of "
                           "camera_info_topic (the node waits for it); config: those of "
                           "[sensing]", *_choice("topic", "config")),
        "joint_states_topic": Key(str, "/joint_states", "sensor_msgs/JointState topic",
                                  *_topic_chk),
        "joint_names": Key(str, "", "the robot's joints in command order, comma-separated, "
                           "matched by name in joint_states ('' = the robot's own: a URDF's "
                           "movable joints, joint_x..joint_c for the gantry)"),
        "status_topic": Key(str, "~/status", "diagnostic_msgs/DiagnosticArray: state, stop "
                            "reason, rejected messages", *_topic_chk),
        "state_topic": Key(str, "~/state", "std_msgs/Float64MultiArray: t, nu, phase, lambda, "
                           "sigma2, enabled, stopped, depths Z_hat (docs/howto/ros2.md)",
                           *_topic_chk),
        "enable_topic": Key(str, "~/enable", "std_msgs/Bool: true starts (or resumes after "
                            "a stop), false stops", *_topic_chk),
        "image_qos": Key(str, "sensor_data", "QoS of the image subscription",
                         *_choice("sensor_data", "reliable")),
        "command_qos": Key(str, "reliable", "QoS of the command publication",
                           *_choice("sensor_data", "reliable")),
        "image_timeout_s": Key(float, 0.25, "no image for this long: safety stop",
                               *_range(0.001, 60.0)),
        "joint_timeout_s": Key(float, 0.2, "no joint state for this long: safety stop "
                               "(output = 'joints')", *_range(0.001, 60.0)),
        "max_image_age_s": Key(float, 0.5, "an image whose stamp is older than this (or in "
                               "the future by more than it) on arrival: safety stop",
                               *_range(0.001, 60.0)),
        "brake_decel": Key(float, 0.0, "deceleration of the braking ramp of a stop (m/s^2, "
                           "rad/s^2); 0: the robot's acceleration limits (1.0 if it has none)",
                           _nonneg, ">= 0"),
        "enabled": Key(bool, True, "start enabled (false: wait for true on enable_topic)",
                       allowed="true or false"),
        "status_hz": Key(float, 10.0, "rate of status_topic and state_topic (Hz)",
                         *_range(0.1, 100.0)),
        "sim_joint_hz": Key(float, 125.0, "vsasfm sim-node: rate of joint_states (Hz)",
                            *_range(1.0, 250.0)),
        "rt_priority": Key(int, 0, "real-time priority (SCHED_FIFO, 1-99) of the node's "
                           "tick thread, the camera process one below (20 on a robot "
                           "computer: below ros2_control's controller manager, 50); 0 (the "
                           "default): normal scheduling; where the system refuses it (no "
                           "CAP_SYS_NICE or rtprio limit) the node says so in one line and "
                           "runs at normal priority",
                           *_range(0, 99)),
    },
}


def schema_defaults() -> dict[str, dict[str, Any]]:
    """The values of :data:`SCHEMA` (the paper profile's, a fresh nested dict)."""
    return {sec: {k: copy.deepcopy(key.default) for k, key in keys.items()}
            for sec, keys in SCHEMA.items()}


def defaults(profile: str = DEFAULT_PROFILE) -> dict[str, dict[str, Any]]:
    """The default configuration of ``profile`` (:mod:`vsasfm.sim.profiles`; a fresh
    nested dict)."""
    if profile not in PROFILES:
        raise ConfigError(f"run.profile: unknown profile {profile!r} (allowed: "
                          f"{', '.join(PROFILES)})")
    cfg = schema_defaults()
    cfg["run"]["profile"] = profile
    apply_profile(cfg, profile)
    return cfg


def _plain(value: Any) -> Any:
    """A NumPy scalar or array (the Python API) as the Python number, bool or list it
    holds; anything else as it is."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    return value


def _coerce(sec: str, name: str, key: Key, value: Any) -> Any:
    full = f"{sec}.{name}"
    value = _plain(value)
    if key.type is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{full}: expected a number, got {_short(value)}")
        value = _finite(full, value)
    elif key.type is int:
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                value = int(value)
            else:
                raise ConfigError(f"{full}: expected an integer, got {_short(value)}")
        if abs(value) > MAX_INT:
            raise ConfigError(f"{full}: {_short(value)} is too large (allowed: "
                              f"{key.allowed or 'an integer'} and |x| <= 2**63 - 1)")
    elif key.type is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{full}: expected true or false, got {value!r}")
    elif key.type is str:
        if not isinstance(value, str):
            raise ConfigError(f"{full}: expected a string ({key.allowed}), got {_short(value)}")
        _utf8(full, value)
    elif isinstance(key.type, tuple) or key.type is dict:
        value = _mixed(full, key, value)
    elif key.type is list and key.empty_ok and isinstance(value, (list, tuple)) \
            and len(value) == 0:
        return []  # not set
    elif key.type is list and key.strings:
        if not isinstance(value, (list, tuple)) or len(value) > 64 \
                or not all(isinstance(v, str) and v.strip() for v in value):
            raise ConfigError(f"{full}: expected a list of at most 64 non-empty strings "
                              f"({key.allowed}), got {_short(value)}")
        value = list(value)
        for v in value:
            _utf8(full, v)
    elif key.type is list and key.ints:
        value = _int_list(full, value)
    elif key.type is list and key.item_length is not None:
        n = key.item_length
        if not isinstance(value, (list, tuple)) or len(value) > MAX_POINTS:
            raise ConfigError(f"{full}: expected a list of at most {MAX_POINTS} "
                              f"[{', '.join('x' * n)}] lists of {n} numbers ({key.allowed}), "
                              f"got {_short(value)}")
        value = [_float_list(f"{full}[{i}]", v, n) for i, v in enumerate(value)]
    elif key.type is list:
        value = _float_list(full, value, key.length)
    if key.check is not None and not key.check(value):
        raise ConfigError(f"{full}: {_short(value)} is not allowed (allowed: {key.allowed})")
    return value


def _mixed(full: str, key: Key, value: Any) -> Any:
    """A key taking a string, a list of numbers or a table ``{name = number}`` (the types of
    ``key.type``): the value with its numbers as floats, or a :class:`ConfigError`."""
    types = key.type if isinstance(key.type, tuple) else (key.type,)
    if isinstance(value, str) and str in types:
        _utf8(full, value)
        return value
    if isinstance(value, (list, tuple)) and list in types:
        return _float_list(full, value, -1)
    if isinstance(value, dict) and dict in types:
        out = {}
        for k, v in value.items():
            _utf8(full, str(k))
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ConfigError(f"{full}.{k}: expected a number, got {_short(v)} (allowed: "
                                  f"{key.allowed})")
            out[str(k)] = _finite(f"{full}.{k}", v)
        return out
    raise ConfigError(f"{full}: got {_short(value)} (allowed: {key.allowed})")


def _utf8(full: str, text: str) -> None:
    """A :class:`ConfigError` if ``text`` is not Unicode text that UTF-8 can hold (a byte of
    another encoding given on the command line arrives as a lone surrogate, which no file
    written beside the results could hold)."""
    try:
        text.encode("utf-8")
    except UnicodeEncodeError as exc:
        raise ConfigError(f"{full}: {_short(text)} is not UTF-8 text (character "
                          f"{exc.start}; allowed: UTF-8 text)") from None


def _short(value: Any, n: int = 80) -> str:
    """``repr(value)`` cut to ``n`` characters (a message stays one readable line)."""
    r = repr(value)
    if isinstance(value, int) and len(r) > n:
        return f"an integer of {len(r)} digits"
    return r if len(r) <= n else r[:n - 3] + "..."


def _finite(full: str, v: Any) -> float:
    """``v`` (an int or float) as a finite float, or a :class:`ConfigError`."""
    try:
        f = float(v)
    except OverflowError:
        raise ConfigError(f"{full}: {_short(v)} is too large for a number (allowed: finite "
                          "numbers, |x| < 1.8e308)") from None
    if not math.isfinite(f):
        raise ConfigError(f"{full}: expected a finite number, got {_short(v)}")
    return f


def _float_list(full: str, value: Any, length: int | None) -> list[float]:
    """``value`` as a list of ``length`` finite floats (``length = -1``: 1 to 64 of them), or
    a :class:`ConfigError`."""
    ok = isinstance(value, (list, tuple)) and (
        1 <= len(value) <= 64 if length == -1 else len(value) == length)
    if not ok:
        what = "1 to 64" if length == -1 else str(length)
        raise ConfigError(f"{full}: expected a list of {what} numbers, got {_short(value)}")
    out = []
    for v in value:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            what = "1 to 64" if length == -1 else str(length)
            raise ConfigError(f"{full}: expected a list of {what} finite numbers, "
                              f"got {_short(value)}")
        out.append(_finite(full, v))
    return out


def _int_list(full: str, value: Any) -> list[int]:
    """``value`` as a list of 1 to 64 integers, or a :class:`ConfigError`."""
    ok = isinstance(value, (list, tuple)) and 1 <= len(value) <= 64 and all(
        (isinstance(v, int) and not isinstance(v, bool))
        or (isinstance(v, float) and v.is_integer()) for v in value)
    if not ok:
        raise ConfigError(f"{full}: expected a list of 1 to 64 integers, got {_short(value)}")
    return [int(v) for v in value]


def merge(base: Mapping[str, Mapping[str, Any]], update: Mapping[str, Any]) -> dict:
    """Validate ``update`` against :data:`SCHEMA` and merge it into a copy of ``base``."""
    out = {s: dict(v) for s, v in base.items()}
    for sec, vals in update.items():
        if sec not in SCHEMA:
            raise ConfigError(f"{sec}: unknown section (allowed: {', '.join(SCHEMA)})")
        if not isinstance(vals, Mapping):
            raise ConfigError(f"{sec}: expected a table of keys, got {_short(vals)}")
        for name, value in vals.items():
            if name not in SCHEMA[sec]:
                raise ConfigError(f"{sec}.{name}: unknown key (allowed in [{sec}]: "
                                  f"{', '.join(SCHEMA[sec])})")
            out[sec][name] = _coerce(sec, name, SCHEMA[sec][name], value)
    old_p = base.get("run", {}).get("profile", DEFAULT_PROFILE)
    old_t = base.get("scene", {}).get("target", "square")
    if "run" in out and out["run"].get("profile", old_p) != old_p:
        held = target_held(out, old_t) if "scene" in out else {}
        rebase(out, old_p, out["run"]["profile"], update, schema_defaults())
        keep_target(out, held, update)
    new_t = out.get("scene", {}).get("target", old_t)
    if new_t != old_t:  # a primitive's own start and gains (vsasfm.sim.target_defaults)
        sd = schema_defaults()
        prof = out.get("run", {}).get("profile", DEFAULT_PROFILE)
        retarget(out, old_t, new_t, update,
                 lambda sec, key: profile_value(prof, sec, key, sd[sec][key]))
    check_consistency(out)
    return out


def check_consistency(cfg: Mapping[str, Mapping[str, Any]]) -> None:
    """Cross-key constraints."""
    g = cfg["gains"]
    if g["nu_T"] >= g["nu_bar_T"]:
        raise ConfigError(f"gains.nu_T: must be < gains.nu_bar_T (got nu_T={g['nu_T']}, "
                          f"nu_bar_T={g['nu_bar_T']})")
    r = cfg["run"]
    for k in ("command_hz", "log_hz"):
        if r["control_hz"] % r[k] != 0:
            raise ConfigError(f"run.{k}: must divide run.control_hz={r['control_hz']} "
                              f"(got {r[k]})")
    if cfg["sensing"]["fps"] > r["control_hz"]:
        raise ConfigError("sensing.fps: must be <= run.control_hz")
    ticks = r["duration_s"] * r["control_hz"]
    if ticks < 1.0 - 1e-9:  # nothing would be simulated: a run of its first tick only
        raise ConfigError(f"run.duration_s: {r['duration_s']:g} s is shorter than one control "
                          f"tick (allowed: >= 1 / run.control_hz = {1.0 / r['control_hz']:g} s)")
    if ticks > MAX_TICKS:
        raise ConfigError(f"run.duration_s: {r['duration_s']:g} s at run.control_hz = "
                          f"{r['control_hz']} Hz is {ticks:.3g} ticks (allowed: "
                          f"duration_s * control_hz <= {MAX_TICKS} ticks, the trace is held "
                          "in memory)")
    if cfg["robot"]["plant"] == "mujoco" and cfg["robot"]["name"] not in ("gantry", "urdf"):
        raise ConfigError("robot.plant: 'mujoco' is available for robot.name = 'gantry' or "
                          "'urdf'")
    c = cfg["control"]
    if c["jl_rho1"] >= c["jl_rho"]:
        raise ConfigError(f"control.jl_rho1: must be < control.jl_rho (full strength nearer "
                          f"the limit than the activation; got jl_rho1={c['jl_rho1']}, "
                          f"jl_rho={c['jl_rho']})")
    check_urdf_keys(cfg["robot"])
    check_target(cfg["scene"])
    se = cfg["sensing"]
    if not se["calibration"].strip() and se["undistort"] is not True:
        raise ConfigError("sensing.undistort: goes with sensing.calibration (a camera without "
                          "a calibration file has no distortion to correct); remove it")
    for k, side in (("u0", "width"), ("v0", "height")):
        if not 0.0 <= se[k] <= se[side]:  # the principal point is a pixel of the image
            raise ConfigError(f"sensing.{k}: {se[k]:g} px is outside the image (allowed: 0 to "
                              f"sensing.{side} = {se[side]} px)")
    for k in ("px", "py"):  # the calibration file's focal lengths get the same bound
        least = min_focal_px(se["width"], se["height"])
        if not se[k] >= least:
            raise ConfigError(f"sensing.{k}: {se[k]:g} px is too short a focal length for "
                              f"the {se['width']}x{se['height']} image (allowed: at least "
                              f"{least:g} px, 1/100 of the image size, a field of view under "
                              "178 deg; a focal length is in pixels, not mm)")
    if se["mode"] != "ideal" and se["latency_ms"] * 1e-3 > r["duration_s"]:
        raise ConfigError(f"sensing.latency_ms: {se['latency_ms']:g} ms is longer than "
                          f"run.duration_s = {r['duration_s']:g} s: no frame would reach the "
                          "controller (allowed: a latency shorter than the run)")
    e = cfg["robot"]["eMc"]
    if any(abs(x) > MAX_EMC_M for x in e[:3]) or any(abs(x) > 360.0 for x in e[3:]):
        raise ConfigError(f"robot.eMc: {e} (allowed: a translation within +-{MAX_EMC_M:g} m "
                          "of the camera link and a theta-u rotation within +-360 deg)")


#: The largest offset (m) of the camera from its link (``robot.eMc``).
MAX_EMC_M = 100.0


def check_urdf_keys(rb: Mapping[str, Any]) -> None:
    """``robot.urdf`` and ``robot.camera_frame`` are required by ``robot.name = 'urdf'`` and
    go with it only (as ``robot.eMc``, which must stay at zeros for another robot), so a
    configuration never carries a robot description that is silently ignored. Whether the
    file and the frame exist is checked by :func:`vsasfm.sim.scene.build_scene`."""
    if rb["name"] == "urdf":
        for k in ("urdf", "camera_frame"):
            if not rb[k].strip():
                allowed = SCHEMA["robot"][k].allowed.removeprefix("'' or ")
                raise ConfigError(f"robot.{k}: required by robot.name='urdf' (allowed: "
                                  f"{allowed})")
        return
    for k in ("urdf", "camera_frame", "locked_joints", "package_dirs"):
        if rb[k]:
            raise ConfigError(f"robot.{k}: goes with robot.name='urdf', not with "
                              f"robot.name={rb['name']!r}; remove it")
    if not isinstance(rb["acceleration_limits"], str):
        raise ConfigError(f"robot.acceleration_limits: limit values go with robot.name="
                          f"'urdf', not with robot.name={rb['name']!r} (allowed: 'saturate' "
                          "or 'off')")
    if rb["meshes"] is not True:
        raise ConfigError(f"robot.meshes: goes with robot.name='urdf', not with "
                          f"robot.name={rb['name']!r}; remove it")
    if any(x != 0.0 for x in rb["eMc"]):
        raise ConfigError(f"robot.eMc: goes with robot.name='urdf', not with "
                          f"robot.name={rb['name']!r}; remove it")


def _resolve_file_paths(data: dict[str, Any], folder: Path) -> None:
    """Rewrite a relative ``robot.urdf`` or ``sensing.calibration`` of a configuration file
    against the file's folder (``package:`` names and absolute paths are kept), so the
    resolved configuration written beside the results names the same file from anywhere."""
    tab = data.get("robot")
    dirs = tab.get("package_dirs") if isinstance(tab, dict) else None
    if isinstance(tab, dict) and isinstance(dirs, list):
        tab["package_dirs"] = [str((folder / Path(d).expanduser()).resolve())
                               if isinstance(d, str) and d.strip()
                               and not Path(d).expanduser().is_absolute() else d for d in dirs]
    for sec, key in (("robot", "urdf"), ("sensing", "calibration")):
        tab = data.get(sec)
        if not isinstance(tab, dict):
            continue
        v = tab.get(key)
        if isinstance(v, str) and v.strip() and not v.startswith("package:"):
            p = Path(v).expanduser()
            if not p.is_absolute():
                tab[key] = str((folder / p).resolve())


def check_target(sc: Mapping[str, Any]) -> None:
    """The target keys of ``[scene]``: one geometry key per ``scene.target``, a sound geometry.

    Each target kind reads one key (:data:`TARGET_KEYS`; ``apriltag`` the three
    :data:`TAG_KEYS`); the keys of the other kinds must be left unset (``[]``; ``side_m`` and
    the tag keys at their defaults, since a resolved configuration always carries them), so
    that a configuration never holds a geometry that is silently ignored. An ``apriltag``
    target is checked by :func:`check_tags`.
    A ``points`` target needs ``N >= 3`` points, no two closer than :data:`POINT_TOL_M`, not
    all within :data:`POINT_TOL_M` of one line: collinear points leave the rotation about
    their line unobservable (the interaction matrix has rank < 6 at every pose), so no
    pose can be servoed. The visibility of the target (at the desired and the initial pose,
    which needs the intrinsics) is checked by :func:`vsasfm.sim.scene.build_scene`.
    """
    kind = sc["target"]
    want = TARGET_KEYS[kind]
    keys_of = {other: (TAG_KEYS if other == "apriltag" else PRIMITIVE_KEYS.get(other, (key,)))
               for other, key in TARGET_KEYS.items()}
    for other, keys in keys_of.items():
        if other == kind:
            continue
        for key in keys:
            if key in keys_of[kind]:
                continue
            default = SCHEMA["scene"][key].default
            unset = (sc[key] == default if key in ("side_m", *TAG_KEYS, "radius_m",
                                                   "axis_length_m") else not sc[key])
            if not unset:
                raise ConfigError(f"scene.{key}: goes with scene.target={other!r}, not with "
                                  f"scene.target={kind!r} (which reads scene.{want}); "
                                  "remove it")
    proj = sc["projection"]
    if (kind in PRIMITIVE_KEYS and proj == "planar") or (kind == "apriltag"
                                                         and proj == "spherical"):
        raise ConfigError(f"scene.projection: {proj!r} is not available with scene.target="
                          f"{kind!r} (allowed: 'auto', "
                          + ("'spherical')" if kind in PRIMITIVE_KEYS else "'planar')"))
    if kind == "apriltag":
        check_tags(sc)
        return
    if kind in PRIMITIVE_KEYS:
        return
    if kind != "square" and not sc[want]:
        raise ConfigError(f"scene.{want}: required by scene.target={kind!r} "
                          f"(allowed: {SCHEMA['scene'][want].allowed.removeprefix('[] or ')})")
    if kind != "points":
        return
    P = np.asarray(sc["points_m"], dtype=np.float64)
    n = P.shape[0]
    if n < 3:
        raise ConfigError(f"scene.points_m: {n} point(s); a target needs N >= 3 points "
                          "(allowed: a list of N >= 3 [x, y, z])")
    d = np.linalg.norm(P[:, None, :] - P[None, :, :], axis=2)
    i, j = np.triu_indices(n, 1)
    k = int(np.argmin(d[i, j]))
    if d[i[k], j[k]] < POINT_TOL_M:
        raise ConfigError(f"scene.points_m: points {i[k]} and {j[k]} coincide (distance "
                          f"{d[i[k], j[k]]:.3g} m < {POINT_TOL_M} m; allowed: distinct points)")
    C = P - P.mean(axis=0)
    u = np.linalg.svd(C)[2][0]  # direction of the best-fit line
    off_line = np.linalg.norm(C - np.outer(C @ u, u), axis=1).max()
    if off_line < POINT_TOL_M:
        raise ConfigError(f"scene.points_m: the {n} points are collinear (all within "
                          f"{off_line:.3g} m of one line): the rotation about that line is "
                          "unobservable, the interaction matrix has rank < 6 (allowed: points "
                          "spanning a plane or a volume)")


def check_tags(sc: Mapping[str, Any]) -> None:
    """An AprilTag target: ids of the 36h11 family, distinct; a board's spacing leaves each
    tag a white quiet zone of at least one cell (``tag_spacing_m >= tag_size_m / 4``)."""
    ids = list(sc["tag_ids"])
    bad = [i for i in ids if not 0 <= i < TAG36H11_COUNT]
    if bad:
        raise ConfigError(f"scene.tag_ids: {bad[0]} is not an AprilTag 36h11 id (allowed: "
                          f"distinct integers in 0..{TAG36H11_COUNT - 1})")
    if len(set(ids)) != len(ids):
        dup = next(i for i in ids if ids.count(i) > 1)
        raise ConfigError(f"scene.tag_ids: id {dup} appears twice (allowed: distinct "
                          f"integers in 0..{TAG36H11_COUNT - 1})")
    sp, size = sc["tag_spacing_m"], sc["tag_size_m"]
    if len(ids) > 1 and 0.0 < sp < 0.25 * size:
        raise ConfigError(f"scene.tag_spacing_m: {sp} m leaves the tags less than a 1-cell "
                          f"quiet zone (allowed: 0 (auto) or >= tag_size_m / 4 = "
                          f"{0.25 * size:.6g} m)")


def parse_override(text: str) -> tuple[str, str, Any]:
    """Parse ``section.key=value`` (value in TOML syntax, bare words taken as strings)."""
    if not isinstance(text, str):
        raise ConfigError(f"--set {text!r}: expected a 'section.key=value' string")
    if "=" not in text or "." not in text.split("=", 1)[0]:
        raise ConfigError(f"--set {text!r}: expected section.key=value")
    lhs, rhs = text.split("=", 1)
    sec, name = (part.strip() for part in lhs.split(".", 1))
    if not sec or not name:
        raise ConfigError(f"--set {text!r}: expected section.key=value (a section and a key "
                          "name on either side of the dot)")
    try:
        value = tomllib.loads(f"v = {rhs.strip()}")["v"]
    except (tomllib.TOMLDecodeError, KeyError, RecursionError):
        value = rhs.strip()
    return sec, name, value


#: The files of the other commands, by the table that marks them (a user giving one where a
#: run configuration goes is told which command reads it).
_OTHER_FILES = {"sweep": ("a sweep file", "vsasfm sweep FILE"),
                "study": ("a study file", "vsasfm study FILE"),
                "part": ("a study file", "vsasfm study FILE"),
                "sequence": ("a sequence's manifest", "vsasfm estimate FOLDER")}

#: The largest configuration or sweep file read (a TOML file of settings is a few kB).
MAX_FILE_BYTES = 1_000_000


def read_toml(p: Path, what: str) -> dict[str, Any]:
    """The TOML file ``p`` as a dict, or a one-line :class:`ConfigError` starting with
    ``what`` (not a readable file, larger than :data:`MAX_FILE_BYTES`, not UTF-8, not TOML).
    A UTF-8 byte-order mark at the start is dropped."""
    try:
        size = p.stat().st_size
        if size > MAX_FILE_BYTES:
            raise ConfigError(f"{what}: {p} is {size} bytes (allowed: a TOML file of at most "
                              f"{MAX_FILE_BYTES} bytes)")
        raw = p.read_bytes()
    except OSError as exc:
        raise ConfigError(f"{what}: cannot read {str(p)!r} ({exc.strerror})") from None
    try:
        text = raw.decode("utf-8-sig")  # a byte-order mark (Windows editors) is dropped
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{what}: {p} is not UTF-8 text (byte {raw[exc.start]:#04x} at "
                          f"offset {exc.start}; allowed: a TOML file)") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{what}: {p} is not valid TOML ({exc})") from None
    except RecursionError:
        raise ConfigError(f"{what}: {p} is nested too deeply to be a configuration") from None


def load(
    path: str | Path | None = None,
    overrides: list[str] | None = None,
    base: Mapping[str, Mapping[str, Any]] | None = None,
    profile: str = DEFAULT_PROFILE,
) -> dict[str, dict[str, Any]]:
    """Defaults <- ``base`` <- TOML file ``path`` <- ``--set`` overrides, all validated.

    ``profile``: the profile of the defaults (:mod:`vsasfm.sim.profiles`) when none of the
    layers names one (``run.profile``); a layer that does switches the keys left at the
    defaults to its profile's."""
    cfg = defaults(profile) if base is None else merge(defaults(profile), base)
    if path is not None:
        if not isinstance(path, (str, Path)):
            raise ConfigError(f"path: expected a configuration file path, got {_short(path)} "
                              "(allowed: a path; a mapping of sections goes in base=)")
        p = Path(path)
        if not p.is_file():
            raise ConfigError(f"config: {str(p)!r} is a folder (allowed: a TOML file)"
                          if p.is_dir() else f"config: no such file {str(p)!r}")
        data = read_toml(p, "config")
        for table, (what, cmd) in _OTHER_FILES.items():  # another vsasfm file: its command
            if table in data and table not in SCHEMA:
                raise ConfigError(f"config: {p} is {what} (its [{table}] table), not a run "
                                  f"configuration (it goes to `{cmd}`)")
        data.pop("meta", None)
        _resolve_file_paths(data, p.resolve().parent)
        cfg = merge(cfg, data)
    if isinstance(overrides, str):  # a list of them, not the characters of one
        raise ConfigError(f"overrides: expected a list of 'section.key=value' strings, got "
                          f"the string {_short(overrides)} (allowed: [{_short(overrides)}])")
    upd: dict[str, dict[str, Any]] = {}
    for text in overrides or []:
        sec, name, value = parse_override(text)
        upd.setdefault(sec, {})[name] = value
    if upd:
        cfg = merge(cfg, upd)
    return cfg


def to_toml(cfg: Mapping[str, Mapping[str, Any]]) -> str:
    """Serialize a resolved configuration as TOML (written beside every result)."""
    lines: list[str] = []
    for sec, vals in cfg.items():
        lines.append(f"[{sec}]")
        for k, v in vals.items():
            lines.append(f"{k} = {_toml_value(v)}")
        lines.append("")
    return "\n".join(lines)


#: The escapes of a TOML basic string (other control characters: ``\\uXXXX``), so a value
#: with a line break or a tab reads back as written.
_TOML_ESCAPES = {"\\": "\\\\", '"': '\\"', "\b": "\\b", "\t": "\\t", "\n": "\\n",
                 "\f": "\\f", "\r": "\\r"}


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + "".join(_TOML_ESCAPES.get(c) or (f"\\u{ord(c):04x}" if ord(c) < 0x20
                                                      or ord(c) == 0x7F else c)
                             for c in v) + '"'
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, Mapping):
        return "{" + ", ".join(f"{_toml_value(str(k))} = {_toml_value(x)}"
                               for k, x in v.items()) + "}"
    return str(v)


# ----------------------------------------------------------------------------- typed view
# A resolved configuration travels through the simulator as a :class:`Config`: one frozen,
# typed section per table of the schema (attribute access, checked by mypy and by
# ``tests/test_config_typed.py`` against :data:`SCHEMA`, so the two cannot drift). The
# nested mapping remains the file format (TOML in, ``config.toml`` out) and what
# :class:`~vsasfm.sim.types.RunResult` records.
@dataclass(frozen=True)
class RunSection:
    case: str
    duration_s: float
    control_hz: int
    command_hz: int
    log_hz: int
    seed: int
    velocity_feedback: str
    stop_nu: float
    engine: str
    profile: str


@dataclass(frozen=True)
class RobotSection:
    name: str
    plant: str
    urdf: str
    camera_frame: str
    eMc: tuple[float, ...]
    velocity_limits: str
    acceleration_limits: str | tuple[float, ...] | Mapping[str, float]
    locked_joints: Mapping[str, float]
    package_dirs: tuple[str, ...]
    meshes: bool


@dataclass(frozen=True)
class SceneSection:
    target: str
    side_m: float
    size_m: tuple[float, ...]
    points_m: tuple[tuple[float, ...], ...]
    tag_size_m: float
    tag_ids: tuple[int, ...]
    tag_spacing_m: float
    radius_m: float
    axis_length_m: float
    projection: str
    z_star_m: float
    init_translation_m: tuple[float, ...]
    init_rotation_deg: tuple[float, ...]
    home_q: tuple[float, ...]
    z_hat0_m: float


@dataclass(frozen=True)
class SensingSection:
    mode: str
    fps: float
    noise_px: float
    latency_ms: float
    width: int
    height: int
    px: float
    py: float
    u0: float
    v0: float
    margin_px: float
    image_noise: float
    blur_px: float
    calibration: str
    undistort: bool


@dataclass(frozen=True)
class GainsSection:
    k_p: float
    k_v: float
    k_d1: float
    k_d2: float
    k_sigma: float
    nu_T: float
    nu_bar_T: float
    delta_T: float
    mu_guard: float
    mu_guard_width: float
    mu_guard_latch: float


@dataclass(frozen=True)
class ActiveSection:
    strategy: str
    speed_mps: float
    speed_gain: float


@dataclass(frozen=True)
class SwitchingSection:
    estimation_aware: bool
    excitation_efolds: float
    excitation_fade: float
    fade_time_s: float
    explore_nu: float
    explore_speed_mps: float
    explore_turn_rate: float
    centroid_bandwidth: float
    visibility_margin_px: float
    explore_rate_fraction: float


@dataclass(frozen=True)
class ControlSection:
    joint_limits: str
    jl_rho: float
    jl_rho1: float
    k_jl: float
    limits: str
    qp_margin: float


@dataclass(frozen=True)
class NodeSection:
    name: str
    domain_id: int
    output: str
    command_hz: int
    command_topic: str
    twist_topic: str
    twist_frame: str
    image_topic: str
    compressed: bool
    camera_info_topic: str
    camera_info: str
    joint_states_topic: str
    joint_names: str
    status_topic: str
    state_topic: str
    enable_topic: str
    image_qos: str
    command_qos: str
    image_timeout_s: float
    joint_timeout_s: float
    max_image_age_s: float
    brake_decel: float
    enabled: bool
    status_hz: float
    sim_joint_hz: float
    rt_priority: int


@dataclass(frozen=True)
class ObserverSection:
    alpha: float
    h_mode: HMode
    h_min: float
    h_const: float
    integrator: Integrator


def _frozen(v: Any) -> Any:
    if isinstance(v, (list, tuple)):
        return tuple(_frozen(x) for x in v)
    return v


def _thawed(v: Any) -> Any:
    if isinstance(v, tuple):
        return [_thawed(x) for x in v]
    return v


_SECTIONS: dict[str, type] = {"run": RunSection, "robot": RobotSection, "scene": SceneSection,
                              "sensing": SensingSection, "gains": GainsSection,
                              "active": ActiveSection, "switching": SwitchingSection,
                              "control": ControlSection, "observer": ObserverSection,
                              "node": NodeSection}


@dataclass(frozen=True)
class Config:
    """A resolved, validated configuration as typed sections (build it with :func:`typed`)."""

    run: RunSection
    robot: RobotSection
    scene: SceneSection
    sensing: SensingSection
    gains: GainsSection
    active: ActiveSection
    switching: SwitchingSection
    control: ControlSection
    observer: ObserverSection
    node: NodeSection

    def to_dict(self) -> dict[str, dict[str, Any]]:
        """The nested mapping (the file format)."""
        return {sec: {f.name: _thawed(getattr(getattr(self, sec), f.name))
                      for f in fields(_SECTIONS[sec])} for sec in _SECTIONS}

    def replace(self, **sections: dict[str, Any]) -> Config:
        """A copy with some keys changed, validated: ``cfg.replace(run={"case": "case0"})``."""
        return typed(merge(self.to_dict(), sections))


def typed(cfg: Config | Mapping[str, Mapping[str, Any]]) -> Config:
    """The :class:`Config` of a resolved configuration (a :class:`Config` is returned as is).

    The mapping must be complete (as :func:`load` and :func:`merge` return it); it is not
    validated again here.
    """
    if isinstance(cfg, Config):
        return cfg
    secs = {}
    for sec, cls in _SECTIONS.items():
        got = cfg.get(sec) if isinstance(cfg, Mapping) else None
        vals: Mapping[str, Any] = got if isinstance(got, Mapping) else {}
        missing = [f.name for f in fields(cls) if f.name not in vals]
        if missing:  # a hand-made mapping: say so, not a KeyError deep in the simulator
            raise ConfigError(f"{sec}.{missing[0]}: missing from the configuration (allowed: "
                              "a resolved configuration, vsasfm.sim.config.load(...) or "
                              "load(base=PARTIAL_MAPPING))")
        secs[sec] = cls(**{f.name: _frozen(vals[f.name]) for f in fields(cls)})
    return Config(**secs)


#: What the simulator's functions accept: a :class:`Config` or its nested mapping.
CfgLike = Config | Mapping[str, Mapping[str, Any]]
