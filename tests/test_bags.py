"""ROS bags in and out: bags written by vsasfm and by other writers estimate as the folder does.

One small synthetic experiment (tests/bag_helpers.py: the gantry moving in front of four
dots, 3 s, 91 frames of 160x120 px, joints at 500 Hz) is written as a sequence folder (the
reference route) and as bags: by vsasfm (``convert``), by ``rosbags`` directly (sqlite3
storage, rgb8 images, joint names shuffled with extra joints, rational_polynomial
CameraInfo) and by the ``mcap`` + ``mcap-ros2-support`` writer (a bare .mcap file,
CompressedImage PNG, TwistStamped motion). Each estimate ends within 1 % of the truth and
within 0.2 % of the folder's. Every fault of a bag is one line on stderr, exit 2.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rosbags")
pytest.importorskip("cv2")

import bag_helpers as B  # noqa: E402
from vsasfm.bags.joints import AFMA6_JOINT_NAMES  # noqa: E402
from vsasfm.cli import main  # noqa: E402


@pytest.fixture(scope="module")
def exp():
    return B.experiment()


@pytest.fixture(scope="module")
def work(tmp_path_factory, exp):
    """The folder, its estimate (the reference) and the vsasfm bag."""
    d = tmp_path_factory.mktemp("bags")
    seq = B.write_folder(exp, d / "seq")
    assert main(["estimate", str(seq), "--out", str(d / "est_folder")]) == 0
    ref = json.loads((d / "est_folder" / "summary.json").read_text())
    assert main(["convert", str(seq), str(d / "bag_vsasfm")]) == 0
    return {"dir": d, "seq": seq, "ref": ref}


def _estimate(work, bag, *opts) -> dict:
    out = work["dir"] / ("est_" + Path(bag).name.replace(".", "_"))
    assert main(["estimate", str(bag), "--out", str(out), *opts]) == 0
    return json.loads((out / "summary.json").read_text())


def _check(work, s: dict) -> None:
    ref = work["ref"]
    assert ref["rel_err_end_vs_truth_max"] < 0.01
    z, zr = np.array(s["Z_hat_end"]), np.array(ref["Z_hat_end"])
    zt = np.array(ref["Z_true_end"])
    assert np.max(np.abs(z / zt - 1)) < 0.01
    assert np.max(np.abs(z / zr - 1)) < 0.002
    assert s["frames_used"] == ref["frames_used"]


# ----------------------------------------------------------------------------- vsasfm's bag
def test_vsasfm_bag_estimates_as_the_folder(work):
    bag = work["dir"] / "bag_vsasfm"
    meta = (bag / "metadata.yaml").read_text()
    assert "storage_identifier: mcap" in meta and "RIHS01_" in meta
    s = _estimate(work, bag)  # topics, target, calibration: the bag's own
    _check(work, s)
    assert "Z_true_end" in s  # the ground truth topic was read
    # an independent reader (the mcap + mcap-ros2-support decoder, as Foxglove reads it)
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with open(next(bag.glob("*.mcap")), "rb") as f:
        rd = make_reader(f, decoder_factories=[DecoderFactory()])
        summ = rd.get_summary()
        assert {sc.encoding for sc in summ.schemas.values()} == {"ros2msg"}
        seen: dict[str, object] = {}
        for _, ch, _, msg in rd.iter_decoded_messages():
            seen.setdefault(ch.topic, msg)
    assert seen["/camera/image_raw"].encoding == "mono8"
    assert seen["/camera/camera_info"].distortion_model == "plumb_bob"
    assert list(seen["/joint_states"].name) == list(AFMA6_JOINT_NAMES)
    assert seen["/tf"].transforms[0].child_frame_id == "camera"
    assert len(seen["/vsasfm/ground_truth"].data) == 4


def test_vsasfm_bag_joint_states_with_the_gantry(work):
    s = _estimate(work, work["dir"] / "bag_vsasfm", "--robot", "gantry")
    _check(work, s)


def test_bag_to_folder_and_back(work):
    d = work["dir"]
    assert main(["convert", str(d / "bag_vsasfm"), str(d / "seq_back")]) == 0
    s = _estimate(work, d / "seq_back")
    _check(work, s)
    assert main(["convert", str(d / "seq_back"), str(d / "bag_again.db3dir"),
                 "--storage", "sqlite3"]) == 0
    assert "sqlite3" in (d / "bag_again.db3dir" / "metadata.yaml").read_text()


# ----------------------------------------------------------------------------- rosbags directly
def _rosbags_bag(exp, path: Path, storage: str, shuffled: bool, encoding: str = "rgb8",
                 stamp_shift: dict | None = None, drop_motion: tuple | None = None,
                 rename: dict | None = None, drop_frames: tuple | None = None) -> Path:
    """The experiment written with rosbags' own Writer (the user's tools)."""
    import cv2
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    T = ts.types
    Header, Time = T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"]
    base = 1_766_275_200 * 10**9  # an epoch stamp, as a real robot's clock

    def hdr(t_ns: int) -> object:
        return Header(stamp=Time(sec=t_ns // 10**9, nanosec=t_ns % 10**9), frame_id="cam")

    w = Writer(path, version=9, storage_plugin=StoragePlugin.SQLITE3 if storage == "sqlite3"
               else StoragePlugin.MCAP)
    w.open()
    ci = w.add_connection("/cam/info", "sensor_msgs/msg/CameraInfo", typestore=ts)
    im = w.add_connection("/cam/image", "sensor_msgs/msg/Image", typestore=ts)
    js = w.add_connection("/robot/joint_states", "sensor_msgs/msg/JointState", typestore=ts)
    names, cols = B.joint_order(shuffled)
    names = [(rename or {}).get(n, n) for n in names]
    msgs = []
    for k, t in enumerate(exp["tf"]):
        if drop_frames and drop_frames[0] <= k < drop_frames[1]:
            continue
        tn = base + int(round(t * 1e9)) + (stamp_shift or {}).get(k, 0)
        g = B.render(exp["uv"][k])
        if encoding == "rgb8":
            data, step = cv2.cvtColor(g, cv2.COLOR_GRAY2RGB).ravel(), 3 * B.W
        else:
            data, step = g.ravel(), B.W
        msgs.append((tn, im, T["sensor_msgs/msg/Image"](
            header=hdr(tn), height=B.H, width=B.W, encoding=encoding, is_bigendian=0,
            step=step, data=data)))
        roi = T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0,
                                                      do_rectify=False)
        c = (B.W - 1) / 2, (B.H - 1) / 2
        msgs.append((tn, ci, T["sensor_msgs/msg/CameraInfo"](
            header=hdr(tn), height=B.H, width=B.W, distortion_model="rational_polynomial",
            d=np.zeros(8), k=np.array([B.F, 0, c[0], 0, B.F, c[1], 0, 0, 1.0]),
            r=np.eye(3).ravel(), p=np.array([B.F, 0, c[0], 0, 0, B.F, c[1], 0, 0, 0, 1, 0.0]),
            binning_x=0, binning_y=0, roi=roi)))
    for k, t in enumerate(exp["tm"]):
        if drop_motion and drop_motion[0] <= t < drop_motion[1]:
            continue
        tn = base + int(round(t * 1e9))
        q = [exp["Q"][k][c] if c >= 0 else 0.5 for c in cols]
        qd = [exp["QD"][k][c] if c >= 0 else 0.0 for c in cols]
        msgs.append((tn, js, T["sensor_msgs/msg/JointState"](
            header=hdr(tn), name=names, position=np.array(q), velocity=np.array(qd),
            effort=np.zeros(0))))
    msgs.sort(key=lambda m: m[0])
    for tn, c, m in msgs:
        w.write(c, tn + 2_000_000, ts.serialize_cdr(m, c.msgtype))  # received 2 ms later
    w.close()
    return path


def _target_file(work, exp) -> Path:
    p = work["dir"] / "target.toml"
    p.write_text(B.target_toml(exp))
    return p


ROSBAGS_OPTS = ["--image-topic", "/cam/image", "--camera-info-topic", "/cam/info",
                "--joints-topic", "/robot/joint_states", "--robot", "gantry"]


def test_rosbags_sqlite3_shuffled_joints_rgb8(work, exp):
    bag = _rosbags_bag(exp, work["dir"] / "bag_rosbags_sqlite", "sqlite3", shuffled=True)
    s = _estimate(work, bag, *ROSBAGS_OPTS, "--target", str(_target_file(work, exp)))
    _check(work, {**s, "Z_true_end": work["ref"]["Z_true_end"]})


# ----------------------------------------------------------------------------- mcap writer
_HEADER = ("================================================================================\n"
           "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n"
           "================================================================================\n"
           "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n")
_COMPRESSED = "std_msgs/Header header\nstring format\nuint8[] data\n" + _HEADER
_TWIST = ("std_msgs/Header header\ngeometry_msgs/Twist twist\n" + _HEADER
          + "================================================================================\n"
          "MSG: geometry_msgs/Twist\nVector3 linear\nVector3 angular\n"
          "================================================================================\n"
          "MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n")


def test_mcap_writer_compressed_images_and_twists(work, exp):
    import cv2
    from mcap_ros2.writer import Writer

    bag = work["dir"] / "foreign.mcap"
    with open(bag, "wb") as f:
        w = Writer(f)
        s_img = w.register_msgdef("sensor_msgs/msg/CompressedImage", _COMPRESSED)
        s_tw = w.register_msgdef("geometry_msgs/msg/TwistStamped", _TWIST)
        ev = []
        for k, t in enumerate(exp["tf"]):
            ok, png = cv2.imencode(".png", B.render(exp["uv"][k]))
            ev.append((t, "/image/compressed", s_img, {"format": "png", "data": png.tobytes()}))
        for k, t in enumerate(exp["tm"]):
            u = exp["U"][k]
            ev.append((t, "/camera/twist", s_tw, {"twist": {
                "linear": {"x": u[0], "y": u[1], "z": u[2]},
                "angular": {"x": u[3], "y": u[4], "z": u[5]}}}))
        ev.sort(key=lambda e: e[0])
        for t, topic, sch, msg in ev:
            n = int(round(t * 1e9))
            msg["header"] = {"stamp": {"sec": n // 10**9, "nanosec": n % 10**9},
                             "frame_id": "camera"}
            w.write_message(topic, sch, msg, log_time=n, publish_time=n)
        w.finish()
    cal = work["seq"] / "calibration.yaml"
    opts = ["--image-topic", "/image/compressed", "--twist-topic", "/camera/twist",
            "--calibration", str(cal), "--target", str(_target_file(work, exp))]
    s = _estimate(work, bag, *opts)
    _check(work, {**s, "Z_true_end": work["ref"]["Z_true_end"]})
    # the receive times of this writer are the stamps: the same estimate
    out = work["dir"] / "est_receive"
    assert main(["estimate", str(bag), "--out", str(out), "--stamps", "receive", *opts]) == 0
    r = json.loads((out / "summary.json").read_text())
    assert r["Z_hat_end"] == s["Z_hat_end"]


# ----------------------------------------------------------------------------- faults
def _fails(capsys, argv: list[str], *needles: str) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    for n in needles:
        assert n in err, err
    return err


def test_missing_topic_lists_the_bags_topics(work, capsys):
    bag = work["dir"] / "bag_vsasfm"
    _fails(capsys, ["estimate", str(bag), "--out", str(work["dir"] / "x1"), "--image-topic",
                    "/nope"], "no topic '/nope'", "/camera/image_raw (sensor_msgs/msg/Image)",
           "/joint_states (sensor_msgs/msg/JointState)")


def test_unsupported_encoding(work, exp, capsys):
    bag = _rosbags_bag(exp, work["dir"] / "bag_yuv", "mcap", shuffled=False,
                       encoding="yuv422")
    _fails(capsys, ["estimate", str(bag), "--out", str(work["dir"] / "x2"), *ROSBAGS_OPTS,
                    "--target", str(_target_file(work, exp))],
           "encoding 'yuv422' is not supported", "mono8")


def test_truncated_bag(work, capsys):
    src = work["dir"] / "bag_vsasfm"
    bag = work["dir"] / "bag_truncated"
    shutil.copytree(src, bag)
    f = next(bag.glob("*.mcap"))
    data = f.read_bytes()
    f.write_bytes(data[: len(data) // 2])
    _fails(capsys, ["estimate", str(bag), "--out", str(work["dir"] / "x3")],
           "truncated or corrupt bag")
    assert not (work["dir"] / "x3").exists()


def test_time_jump_backwards(work, exp, capsys):
    bag = _rosbags_bag(exp, work["dir"] / "bag_jump", "mcap", shuffled=False,
                       encoding="mono8", stamp_shift={40: -200_000_000})
    _fails(capsys, ["estimate", str(bag), "--out", str(work["dir"] / "x4"), *ROSBAGS_OPTS,
                    "--target", str(_target_file(work, exp))],
           "/cam/image: time jump", "--stamps receive")


def test_motion_silence_is_a_time_jump(work, exp, capsys):
    bag = _rosbags_bag(exp, work["dir"] / "bag_silent", "mcap", shuffled=False,
                       encoding="mono8", drop_motion=(1.0, 1.5))
    _fails(capsys, ["estimate", str(bag), "--out", str(work["dir"] / "x5"), *ROSBAGS_OPTS,
                    "--target", str(_target_file(work, exp))],
           "/robot/joint_states: time jump: no motion for 0.5")


def test_missing_joint_names_both_lists(work, exp, capsys):
    bag = _rosbags_bag(exp, work["dir"] / "bag_renamed", "mcap", shuffled=True,
                       encoding="mono8", rename={"joint_c": "wrist_3"})
    _fails(capsys, ["estimate", str(bag), "--out", str(work["dir"] / "x6"), *ROSBAGS_OPTS,
                    "--target", str(_target_file(work, exp))],
           "joint(s) 'joint_c' are not in the messages' names", "wrist_3",
           "[joint_x, joint_y, joint_z, joint_a, joint_b, joint_c]")


def test_joint_states_need_a_robot(work, capsys):
    _fails(capsys, ["estimate", str(work["dir"] / "bag_renamed"), "--out",
                    str(work["dir"] / "x8"), "--image-topic", "/cam/image",
                    "--joints-topic", "/robot/joint_states", "--camera-info-topic",
                    "/cam/info"], "--robot: the motion is the joint states")


def test_bag_options_refused_with_a_folder(work, capsys):
    _fails(capsys, ["estimate", str(work["seq"]), "--out", str(work["dir"] / "x7"),
                    "--twist-topic", "/t"], "--twist-topic: reads a bag")


# ----------------------------------------------------------------------------- units
def test_match_joints_by_name():
    from vsasfm.bags.joints import AFMA6_JOINT_NAMES, match_joints, robot_joint_names
    from vsasfm.errors import ConfigError
    from vsasfm.robots import make_robot

    names, cols = B.joint_order(True)
    idx = match_joints(AFMA6_JOINT_NAMES, names, "t")
    assert [cols[i] for i in idx] == list(range(6))
    assert robot_joint_names(make_robot("gantry")) == AFMA6_JOINT_NAMES
    with pytest.raises(ConfigError, match="'joint_c' are not in"):
        match_joints(AFMA6_JOINT_NAMES, [n for n in names if n != "joint_c"], "t")
    with pytest.raises(ConfigError, match="no joints"):
        robot_joint_names(make_robot("free"))


def test_image_decoding():
    import cv2

    from vsasfm.bags.reader import BagImage

    g = B.render(np.array([[40.0, 50.0]]))
    rgb = cv2.cvtColor(g, cv2.COLOR_GRAY2RGB)
    assert np.abs(BagImage("x", "raw", rgb[:, :, ::-1].ravel(), "bgr8", B.H, B.W,
                           3 * B.W).image.astype(int) - g).max() <= 1
    pad = np.zeros((B.H, B.W + 8), np.uint8)
    pad[:, :B.W] = g
    assert np.array_equal(BagImage("x", "raw", pad.ravel(), "mono8", B.H, B.W,
                                   B.W + 8).image, g)
    g16 = g.astype(">u2") * 257
    assert np.array_equal(BagImage("x", "raw", g16.tobytes(), "mono16", B.H, B.W, 2 * B.W,
                                   big=True).image, g)
    ok, jpg = cv2.imencode(".jpg", g, [cv2.IMWRITE_JPEG_QUALITY, 95])
    assert np.abs(BagImage("x", "compressed", jpg.tobytes(), "jpeg").image.astype(int)
                  - g).max() < 30


def test_camera_info_models():
    from types import SimpleNamespace

    from vsasfm.bags.reader import BagError, calibration_from_camera_info

    k = [B.F, 0, 79.5, 0, B.F, 59.5, 0, 0, 1]
    ok = SimpleNamespace(k=k, width=B.W, height=B.H, distortion_model="rational_polynomial",
                         d=[-0.1, 0.01, 0, 0, 0, 0, 0, 0])
    cal = calibration_from_camera_info(ok, "t")
    assert cal.dist == (-0.1, 0.01, 0.0, 0.0, 0.0) and cal.intrinsics.px == B.F
    bad = SimpleNamespace(**{**ok.__dict__, "d": [0, 0, 0, 0, 0, 0.2, 0, 0]})
    with pytest.raises(BagError, match="k4..k6"):
        calibration_from_camera_info(bad, "t")
    eq = SimpleNamespace(**{**ok.__dict__, "distortion_model": "equidistant",
                            "d": [0.1, 0, 0, 0]})
    with pytest.raises(BagError, match="'equidistant'"):
        calibration_from_camera_info(eq, "t")


# ----------------------------------------------------------------------------- record
@pytest.mark.slow
def test_record_rosbag2_estimates_as_the_recorded_folder(tmp_path):
    """``record --format rosbag2``: the bag of a simulated run, estimated again, gives the
    estimates of the folder of the same run (and of the live run)."""
    pytest.importorskip("mujoco")
    sets = ['sensing.mode="image"', "run.duration_s=1.0", "sensing.width=320",
            "sensing.height=240", "sensing.px=300", "sensing.py=300", "sensing.u0=159.5",
            "sensing.v0=119.5"]
    argv = [x for s in sets for x in ("--set", s)]
    bag, seq = tmp_path / "run_bag", tmp_path / "run_seq"
    assert main(["record", "--scenario", "default", *argv, "--format", "rosbag2",
                 "--out", str(bag)]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run_bag"]  # no leftovers
    assert main(["record", "--scenario", "default", *argv, "--out", str(seq)]) == 0
    res = {}
    for name, src in (("bag", bag), ("seq", seq)):
        assert main(["estimate", str(src), "--out", str(tmp_path / f"est_{name}")]) == 0
        res[name] = json.loads((tmp_path / f"est_{name}" / "summary.json").read_text())
    zb, zs = np.array(res["bag"]["Z_hat_end"]), np.array(res["seq"]["Z_hat_end"])
    assert np.max(np.abs(zb / zs - 1)) < 0.002
    assert res["bag"]["rel_err_vs_live_max"] < 1e-2
    meta = (bag / "metadata.yaml").read_text()
    for topic in ("/camera/image_raw", "/camera/camera_info", "/joint_states", "/tf",
                  "/vsasfm/ground_truth", "/camera/twist"):
        assert f"name: {topic}\n" in meta


# ----------------------------------------------------------------------------- ROS 1
def test_ros1_bag(work, exp):
    """A ROS 1 ``.bag`` (rosbags' ROS 1 writer, Noetic types: CameraInfo's D, K)."""
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    T = ts.types
    bag = work["dir"] / "ros1.bag"
    Header, Time = T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"]
    names, cols = B.joint_order(True)
    msgs = []
    for k, t in enumerate(exp["tf"]):
        n = int(round(t * 1e9)) + 10**9
        h = Header(seq=k, stamp=Time(sec=n // 10**9, nanosec=n % 10**9), frame_id="cam")
        msgs.append((n, "/camera/image_raw", "sensor_msgs/msg/Image", T["sensor_msgs/msg/Image"](
            header=h, height=B.H, width=B.W, encoding="mono8", is_bigendian=0, step=B.W,
            data=B.render(exp["uv"][k]).ravel())))
        c = (B.W - 1) / 2, (B.H - 1) / 2
        msgs.append((n, "/camera/camera_info", "sensor_msgs/msg/CameraInfo",
                     T["sensor_msgs/msg/CameraInfo"](
                         header=h, height=B.H, width=B.W, distortion_model="plumb_bob",
                         D=np.zeros(5), K=np.array([B.F, 0, c[0], 0, B.F, c[1], 0, 0, 1.0]),
                         R=np.eye(3).ravel(), P=np.zeros(12), binning_x=0, binning_y=0,
                         roi=T["sensor_msgs/msg/RegionOfInterest"](
                             x_offset=0, y_offset=0, height=0, width=0, do_rectify=False))))
    for k, t in enumerate(exp["tm"]):
        n = int(round(t * 1e9)) + 10**9
        h = Header(seq=k, stamp=Time(sec=n // 10**9, nanosec=n % 10**9), frame_id="")
        msgs.append((n, "/joint_states", "sensor_msgs/msg/JointState",
                     T["sensor_msgs/msg/JointState"](
                         header=h, name=names, position=np.array(
                             [exp["Q"][k][c] if c >= 0 else 0.0 for c in cols]),
                         velocity=np.array([exp["QD"][k][c] if c >= 0 else 0.0 for c in cols]),
                         effort=np.zeros(0))))
    msgs.sort(key=lambda m: m[0])
    with Writer(bag) as w:
        conns = {}
        for n, topic, mt, m in msgs:
            if topic not in conns:
                conns[topic] = w.add_connection(topic, mt, typestore=ts)
            w.write(conns[topic], n, ts.serialize_ros1(m, mt))
    s = _estimate(work, bag, "--robot", "gantry", "--target", str(_target_file(work, exp)))
    _check(work, {**s, "Z_true_end": work["ref"]["Z_true_end"]})


def test_cdr_decoders_match_rosbags():
    from rosbags.typesys import Stores, get_typestore

    from vsasfm.bags.cdr import JointStateDecoder, twist_stamped_le

    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types
    dec = JointStateDecoder()
    rng = np.random.default_rng(3)
    for k, (frame, names, with_vel) in enumerate([
            ("", ["a"], True), ("base", ["X", "Y", "Z", "A", "B", "C"], True),
            ("base", ["X", "Y", "Z", "A", "B", "C"], True), ("bas", ["j1", "j22", "j333"], False),
            ("base_link_x", ["j1", "j22", "j333"], True), ("b", [], False)]):
        hdr = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](
            sec=1_700_000_000 + k, nanosec=123_456_789), frame_id=frame)
        pos = rng.normal(size=len(names))
        vel = rng.normal(size=len(names)) if with_vel else np.zeros(0)
        raw = ts.serialize_cdr(T["sensor_msgs/msg/JointState"](
            header=hdr, name=names, position=pos, velocity=vel, effort=np.zeros(0)),
            "sensor_msgs/msg/JointState")
        stamp, n2, p2, v2 = dec.decode(raw)
        assert stamp == (1_700_000_000 + k) * 10**9 + 123_456_789
        assert n2 == names and np.array_equal(p2, pos) and np.array_equal(v2, vel)
        u = rng.normal(size=6)
        V3 = T["geometry_msgs/msg/Vector3"]
        raw = ts.serialize_cdr(T["geometry_msgs/msg/TwistStamped"](
            header=hdr, twist=T["geometry_msgs/msg/Twist"](
                linear=V3(x=u[0], y=u[1], z=u[2]), angular=V3(x=u[3], y=u[4], z=u[5]))),
            "geometry_msgs/msg/TwistStamped")
        st, tw = twist_stamped_le(raw)
        assert st == stamp and np.array_equal(tw, u)
    assert dec.decode(b"\x00\x00" + bytes(30)) is None  # big-endian: the caller falls back


def test_frame_gap_is_listed_not_an_error(work, exp):
    """Frames missing from a bag (a dropped burst): the estimator predicts across the gap and
    the summary lists it, as for a folder."""
    bag = _rosbags_bag(exp, work["dir"] / "bag_gap", "mcap", shuffled=False, encoding="mono8",
                       drop_frames=(40, 52))
    s = _estimate(work, bag, *ROSBAGS_OPTS, "--target", str(_target_file(work, exp)))
    assert len(s["gaps"]) == 1 and s["frames_used"] == work["ref"]["frames_used"] - 12
    assert abs(s["gaps"][0][1] - s["gaps"][0][0] - 13 / 30) < 1e-6
    zt = np.array(work["ref"]["Z_true_end"])
    assert np.max(np.abs(np.array(s["Z_hat_end"]) / zt - 1)) < 0.01


def test_cli_refusals(work, capsys, tmp_path):
    seq = work["seq"]
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "mine.txt").write_text("a user's file")
    _fails(capsys, ["convert", str(work["dir"] / "bag_vsasfm"), str(tmp_path / "full")],
           "DST:", "not empty and not a vsasfm output")
    assert (tmp_path / "full" / "mine.txt").read_text() == "a user's file"
    _fails(capsys, ["convert", str(seq), str(tmp_path / "full")], "DST:",
           "not empty and not a vsasfm output")
    _fails(capsys, ["convert", str(tmp_path), str(tmp_path / "b")], "SRC:", "neither a bag")
    _fails(capsys, ["convert", str(work["dir"] / "bag_vsasfm"), str(tmp_path / "s"),
                    "--storage", "sqlite3"], "--storage:")
    _fails(capsys, ["record", "--scenario", "default", "--sensing", "camera", "--format",
                    "rosbag2", "--out", str(tmp_path / "rb")], "sensing.mode", "'image'")
    _fails(capsys, ["estimate", str(work["dir"] / "bag_vsasfm"), "--out",
                    str(tmp_path / "e"), "--robot", "free"], "--robot: 'free'")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["full"]  # nothing half-written


@pytest.mark.slow
def test_joint_states_of_a_urdf_robot(work, exp):
    """The joint states matched by name to a URDF robot (``--robot CONFIG.toml`` and
    ``--set robot.*``): the package's URDF of the gantry, whose joint names the bag uses
    (it models the joint 5-6 coupling as zero, the folder's Afma6 model does not: the two
    estimates differ by 0.24 % here, a model difference, not a reading one)."""
    pytest.importorskip("pinocchio")
    bag = work["dir"] / "bag_rosbags_urdf"
    _rosbags_bag(exp, bag, "mcap", shuffled=True, encoding="mono8")
    cfg = work["dir"] / "arm.toml"
    cfg.write_text('[robot]\nname = "urdf"\nurdf = "package:afma6.urdf"\n'
                   'camera_frame = "camera"\n')
    opts = [o for o in ROSBAGS_OPTS if o not in ("--robot", "gantry")]
    s = _estimate(work, bag, *opts, "--robot", str(cfg), "--target",
                  str(_target_file(work, exp)))
    z = np.array(s["Z_hat_end"])
    assert np.max(np.abs(z / np.array(work["ref"]["Z_true_end"]) - 1)) < 0.01
    assert np.max(np.abs(z / np.array(work["ref"]["Z_hat_end"]) - 1)) < 0.005
    out = work["dir"] / "est_urdf_set"
    assert main(["estimate", str(bag), "--out", str(out), *opts, "--set", 'robot.name="urdf"',
                 "--set", 'robot.urdf="package:afma6.urdf"', "--set",
                 'robot.camera_frame="camera"', "--target", str(_target_file(work, exp))]) == 0
    assert json.loads((out / "summary.json").read_text())["Z_hat_end"] == s["Z_hat_end"]
