"""Bags as users bring them: odd content the reader must refuse in one line, never a
traceback or a silent wrong estimate (docs/bags.md, "Faults").

One short synthetic experiment (tests/bag_helpers.py: the gantry in front of four dots,
1 s, 31 frames of 160x120 px, joints at 500 Hz), written with ``rosbags`` as a foreign
driver would, with one fault each: a CameraInfo topic without messages, a non-finite
distortion coefficient, a calibration of another resolution than the images, a
calibration that changes in the middle of the bag, image and joint stamps of two clocks
that never overlap, a bag folder that lost its ``metadata.yaml``.
"""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("rosbags")
pytest.importorskip("cv2")

import bag_helpers as B  # noqa: E402
from vsasfm.cli import main  # noqa: E402

BASE = 1_766_275_200 * 10**9  # an epoch stamp, as a real robot's clock


@pytest.fixture(scope="module")
def exp():
    return B.experiment(duration=1.0)


@pytest.fixture(scope="module")
def target(tmp_path_factory, exp) -> Path:
    p = tmp_path_factory.mktemp("qa_target") / "target.toml"
    p.write_text(B.target_toml(exp))
    return p


def _bag(exp, path: Path, *, caminfo: Any = None, frame_stamp: Any = None,
         types: dict[str, str] | None = None, storage: str = "mcap",
         gripper: bool = False, arm: bool = True) -> Path:
    """The experiment as a rosbag2 bag (``/camera/image_raw`` mono8, ``/camera/camera_info``,
    ``/joint_states``); ``caminfo(k, msg) -> msg | None`` edits the k-th CameraInfo,
    ``frame_stamp(k, ns) -> ns`` the image stamps; ``types``: connections added up front;
    ``gripper``: a second publisher's JointState (a gripper's two fingers) after each of the
    arm's on ``/joint_states``, stamped 0.3 ms later; ``arm``: the arm's joint states."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types

    def hdr(n: int) -> Any:
        return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](
            sec=n // 10**9, nanosec=n % 10**9), frame_id="cam")

    def info(n: int, f: float = B.F, w: int = B.W, h: int = B.H) -> Any:
        c = (w - 1) / 2, (h - 1) / 2
        return T["sensor_msgs/msg/CameraInfo"](
            header=hdr(n), height=h, width=w, distortion_model="plumb_bob", d=np.zeros(5),
            k=np.array([f, 0, c[0], 0, f, c[1], 0, 0, 1.0]), r=np.eye(3).ravel(),
            p=np.array([f, 0, c[0], 0, 0, f, c[1], 0, 0, 0, 1, 0.0]), binning_x=0,
            binning_y=0, roi=T["sensor_msgs/msg/RegionOfInterest"](
                x_offset=0, y_offset=0, height=0, width=0, do_rectify=False))

    msgs = []
    for k, t in enumerate(exp["tf"]):
        n = BASE + int(round(t * 1e9))
        s = frame_stamp(k, n) if frame_stamp else n
        msgs.append((n, "/camera/image_raw", "sensor_msgs/msg/Image", T["sensor_msgs/msg/Image"](
            header=hdr(s), height=B.H, width=B.W, encoding="mono8", is_bigendian=0,
            step=B.W, data=B.render(exp["uv"][k]).ravel())))
        ci = caminfo(k, info, s) if caminfo else info(s)
        if ci is not None:
            msgs.append((n, "/camera/camera_info", "sensor_msgs/msg/CameraInfo", ci))
    names = list(B.AFMA6_JOINT_NAMES)
    for k, t in enumerate(exp["tm"]):
        n = BASE + int(round(t * 1e9))
        if arm:
            msgs.append((n, "/joint_states", "sensor_msgs/msg/JointState",
                         T["sensor_msgs/msg/JointState"](
                             header=hdr(n), name=names, position=exp["Q"][k].copy(),
                             velocity=exp["QD"][k].copy(), effort=np.zeros(0))))
        if gripper:
            msgs.append((n + 300_000, "/joint_states", "sensor_msgs/msg/JointState",
                         T["sensor_msgs/msg/JointState"](
                             header=hdr(n + 300_000), name=["finger_left", "finger_right"],
                             position=np.array([0.01, 0.01]), velocity=np.zeros(0),
                             effort=np.zeros(0))))
    msgs.sort(key=lambda m: m[0])
    w = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP if storage == "mcap"
               else StoragePlugin.SQLITE3)
    w.open()
    conns = {tp: w.add_connection(tp, mt, typestore=ts) for tp, mt in (types or {}).items()}
    for n, tp, mt, m in msgs:
        if tp not in conns:
            conns[tp] = w.add_connection(tp, mt, typestore=ts)
        w.write(conns[tp], n + 2_000_000, ts.serialize_cdr(m, mt))
    w.close()
    return path


def _fails(capsys, argv: list[str], *needles: str, code: int = 2) -> str:
    assert main(argv) == code
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    for n in needles:
        assert n in err, err
    return err


def _estimate_fails(capsys, bag: Path, target: Path, *needles: str) -> None:
    out = bag.parent / f"est_{bag.name}"
    _fails(capsys, ["estimate", str(bag), "--out", str(out), "--robot", "gantry", "--target",
                    str(target)], *needles)
    assert not out.exists()  # nothing written


def test_camera_info_topic_without_messages(exp, target, tmp_path, capsys):
    bag = _bag(exp, tmp_path / "no_info_msgs", caminfo=lambda k, info, s: None,
               types={"/camera/camera_info": "sensor_msgs/msg/CameraInfo"})
    _estimate_fails(capsys, bag, target, "'/camera/camera_info' has no messages",
                    "--calibration")


def test_camera_info_non_finite_distortion(exp, target, tmp_path, capsys):
    def nan_d(k, info, s):
        m = info(s)
        m.d[0] = np.nan
        return m

    bag = _bag(exp, tmp_path / "nan_d", caminfo=nan_d)
    _estimate_fails(capsys, bag, target, "/camera/camera_info", "d = [nan", "finite")


def test_camera_info_non_finite_principal_point(exp, target, tmp_path, capsys):
    def nan_k(k, info, s):
        m = info(s)
        m.k[2] = np.inf
        return m

    bag = _bag(exp, tmp_path / "inf_k", caminfo=nan_k)
    _estimate_fails(capsys, bag, target, "/camera/camera_info", "k = [", "finite")


def test_calibration_of_another_resolution(exp, target, tmp_path, capsys):
    """CameraInfo for 320x240, images of 160x120: the intrinsics are in pixels of another
    image; estimating with them gave depths 14-22 % off without a word."""
    bag = _bag(exp, tmp_path / "other_res", caminfo=lambda k, info, s: info(s, w=320, h=240))
    _estimate_fails(capsys, bag, target, "160x120", "320x240", "/camera/image_raw[0]")


def test_calibration_file_of_another_resolution(exp, tmp_path, target, capsys):
    bag = _bag(exp, tmp_path / "file_res")
    cal = tmp_path / "cal.yaml"
    cal.write_text(B.calibration_yaml().replace(f"image_width: {B.W}", "image_width: 640")
                   .replace(f"image_height: {B.H}", "image_height: 480"))
    out = tmp_path / "est_file_res"
    _fails(capsys, ["estimate", str(bag), "--out", str(out), "--robot", "gantry", "--target",
                    str(target), "--calibration", str(cal)], "160x120", "640x480")
    assert not out.exists()


def test_compressed_image_of_another_resolution(exp, target, tmp_path, capsys):
    """The size of a CompressedImage is known once decoded: the tracker's read checks it."""
    import cv2

    from vsasfm.bags.reader import BagError, BagImage

    ok, png = cv2.imencode(".png", B.render(exp["uv"][0]))
    img = BagImage("bag: /img[0]", "compressed", png.tobytes(), "png", expect=(320, 240))
    with pytest.raises(BagError, match=r"160x120.*320x240"):
        img.image  # noqa: B018
    assert BagImage("x", "compressed", png.tobytes(), "png",
                    expect=(B.W, B.H)).image.shape == (B.H, B.W)


def test_calibration_that_changes_mid_bag(exp, target, tmp_path, capsys):
    """A zoom / a re-calibration in the middle of the bag: only the first CameraInfo was used
    (the later frames then had the wrong intrinsics, silently)."""
    bag = _bag(exp, tmp_path / "changes",
               caminfo=lambda k, info, s: info(s, f=B.F if k < 15 else 1.5 * B.F))
    _estimate_fails(capsys, bag, target, "/camera/camera_info", "message 15",
                    "changes the calibration", "--calibration")


def test_repeated_camera_info_with_other_frame_ids_is_fine(exp, target, tmp_path):
    """The same calibration with every frame (the usual driver; only the header differs)."""
    def other_frame(k, info, s):
        m = info(s)
        m.header.frame_id = "cam" + "x" * (k % 3)
        return m

    bag = _bag(exp, tmp_path / "same", caminfo=other_frame, storage="sqlite3")
    assert main(["estimate", str(bag), "--out", str(tmp_path / "est_same"), "--robot",
                 "gantry", "--target", str(target)]) == 0


def test_image_and_motion_stamps_of_two_clocks(exp, target, tmp_path, capsys):
    """Images stamped with a clock from 0 (simulated time, a camera's own clock), joint
    states with the epoch: no frame falls in the motion's span."""
    bag = _bag(exp, tmp_path / "two_clocks",
               frame_stamp=lambda k, n: n - BASE + 5 * 10**9)
    _estimate_fails(capsys, bag, target, "do not overlap", "/camera/image_raw",
                    "/joint_states", "--stamps receive")
    out = tmp_path / "est_two_clocks_receive"
    assert main(["estimate", str(bag), "--out", str(out), "--robot", "gantry", "--target",
                 str(target), "--stamps", "receive"]) == 0


def test_bag_folder_without_metadata(exp, target, tmp_path, capsys):
    bag = _bag(exp, tmp_path / "lost_meta")
    (bag / "metadata.yaml").unlink()
    mcap = next(bag.glob("*.mcap"))
    for argv in (["estimate", str(bag), "--out", str(tmp_path / "e1"), "--robot", "gantry"],
                 ["estimate", str(bag), "--out", str(tmp_path / "e2")],
                 ["convert", str(bag), str(tmp_path / "c1"), "--robot", "gantry"],
                 ["convert", str(bag), str(tmp_path / "c2")]):
        _fails(capsys, argv, "no metadata.yaml", str(mcap))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["lost_meta"]
    # the storage file itself is a bag
    assert main(["estimate", str(mcap), "--out", str(tmp_path / "e3"), "--robot", "gantry",
                 "--target", str(target)]) == 0


def test_a_second_joint_state_publisher_is_skipped(exp, target, tmp_path, capsys):
    """The arm's joint states interleaved with a gripper driver's on ``/joint_states`` (both
    publish there on many robots): the gripper's messages hold none of the robot's joints
    and are skipped; the estimate is the one of the arm's messages alone. It was an error
    ("the robot's joints are not in the messages' names [finger_left, finger_right]")."""
    import json

    res = {}
    for name, grip in (("arm", False), ("arm_gripper", True)):
        bag = _bag(exp, tmp_path / name, gripper=grip)
        out = tmp_path / f"est_{name}"
        assert main(["estimate", str(bag), "--out", str(out), "--robot", "gantry",
                     "--target", str(target)]) == 0
        res[name] = json.loads((out / "summary.json").read_text())
    assert res["arm_gripper"]["Z_hat_end"] == res["arm"]["Z_hat_end"]
    # only the gripper's messages: the error names what the topic holds
    bag = _bag(exp, tmp_path / "gripper_only", gripper=True, arm=False)
    _estimate_fails(capsys, bag, target, "'joint_x'", "[finger_left, finger_right]")


# ----------------------------------------------------------------------------- folder -> bag
@pytest.fixture(scope="module")
def folder(tmp_path_factory, exp) -> Path:
    return B.write_folder(exp, tmp_path_factory.mktemp("qa_folder") / "seq")


def _rewrite_images(seq: Path, fn: Any) -> None:
    import cv2

    for f in sorted((seq / "images").glob("*.png")):
        cv2.imwrite(str(f), fn(cv2.imread(str(f), cv2.IMREAD_GRAYSCALE)))


def test_folder_frames_of_another_size_than_the_calibration(folder, tmp_path, capsys):
    """Every frame 320x240, calibration.yaml for 160x120: the folder's estimate ran and
    ended 57 % off the truth, without a word."""
    import cv2

    seq = tmp_path / "seq_big"
    shutil.copytree(folder, seq)
    _rewrite_images(seq, lambda g: cv2.resize(g, (2 * B.W, 2 * B.H)))
    out = tmp_path / "est_big"
    _fails(capsys, ["estimate", str(seq), "--out", str(out)], "0000.png", "320x240",
           "160x120")
    assert not out.exists()


def test_folder_of_16_bit_frames_to_a_bag(folder, tmp_path):
    """16-bit grey PNGs (a machine-vision camera's): the folder estimates, its bag was
    refused ('not an 8-bit grey or colour image'); it is written as mono16, lossless."""
    import json

    from rosbags.highlevel import AnyReader

    seq = tmp_path / "seq16"
    shutil.copytree(folder, seq)
    _rewrite_images(seq, lambda g: g.astype(np.uint16) * 257)
    bag = tmp_path / "bag16"
    assert main(["convert", str(seq), str(bag)]) == 0
    with AnyReader([bag]) as rd:
        c = [c for c in rd.connections if c.topic == "/camera/image_raw"]
        _, _, raw = next(rd.messages(connections=c))
        msg = rd.deserialize(raw, c[0].msgtype)
    assert msg.encoding == "mono16" and msg.step == 2 * B.W and msg.is_bigendian == 0
    res = {}
    for name, src in (("folder", seq), ("bag", bag)):
        assert main(["estimate", str(src), "--out", str(tmp_path / f"est_{name}")]) == 0
        res[name] = json.loads((tmp_path / f"est_{name}" / "summary.json").read_text())
    assert np.allclose(res["bag"]["Z_hat_end"], res["folder"]["Z_hat_end"], rtol=2e-3)


def test_an_mcap_file_that_is_not_a_ros_bag(tmp_path, target, capsys):
    """An MCAP file of Foxglove's schemas (the one ``vsasfm export`` writes, profile ''):
    it was 'truncated or corrupt bag (Profile is not ros2.)'; it is a valid file, of another
    kind."""
    pytest.importorskip("mcap")
    from mcap.writer import Writer

    path = tmp_path / "run.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="", library="foxglove-sdk-python/0")
        sid = w.register_schema(name="vsasfm.Series", encoding="jsonschema", data=b"{}")
        cid = w.register_channel(topic="/vsasfm/series", message_encoding="json",
                                 schema_id=sid)
        w.add_message(channel_id=cid, log_time=0, data=b"{}", publish_time=0)
        w.finish()
    for argv in (["estimate", str(path), "--out", str(tmp_path / "e"), "--robot", "gantry",
                  "--target", str(target)], ["convert", str(path), str(tmp_path / "c")]):
        err = _fails(capsys, argv, "not a ROS 2 bag", "profile ''", "foxglove-sdk-python")
        assert "corrupt" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.mcap"]
