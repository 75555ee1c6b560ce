"""The ROS 2 commands with a user's mistakes in their configuration or options: one line,
exit 2, before the node runs (no bus is opened here: the one participant tried is on a
DDS configuration that cannot make it). The commands are given a random domain and a
``--duration``: a check that regressed ends the node, never hangs the suite."""

from __future__ import annotations

import os
import random
import time

import pytest

pytest.importorskip("cyclonedds")

from vsasfm.cli import main  # noqa: E402

DOMAIN = random.Random(os.getpid() ^ time.time_ns()).randrange(20, 230)


def _fails(capsys, argv: list[str], *needles: str) -> None:
    if argv[0] in ("node", "sim-node"):  # bounded and on a domain of its own, whatever happens
        argv = [*argv, "--set", f"node.domain_id={DOMAIN}"]
        if "--duration" not in argv:
            argv += ["--duration", "3"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    for n in needles:
        assert n in err, err


@pytest.mark.parametrize("cmd", ["node", "sim-node"])
def test_duration_must_be_finite(cmd, capsys):
    """``--duration inf`` passed the check (> 0) and ended in ``time.sleep(inf)``:
    OverflowError, a traceback, after the node had started."""
    from vsasfm.errors import ConfigError
    from vsasfm.ros2.commands import _duration

    for v in ("inf", "nan", "-1"):
        with pytest.raises(ConfigError, match="--duration: .* finite"):
            _duration(float(v))
    for v in ("nan", "-1"):  # (inf through the command line: a node that never ends)
        _fails(capsys, [cmd, "--scenario", "default", "--duration", v], "--duration",
               "finite")


@pytest.mark.parametrize("cmd", ["node", "sim-node"])
def test_joint_names_listed_twice(cmd, capsys):
    """A name twice in ``node.joint_names`` was a ValueError traceback from the joint
    matcher (node) or joint states with a repeated name on the bus (sim-node)."""
    _fails(capsys, [cmd, "--scenario", "default", "--set",
                    'node.joint_names="x,y,z,a,a,c"'], "node.joint_names", "'a' listed twice")


def test_sim_node_joint_names_of_another_count(capsys):
    """The sim-node published joint states with 2 names and 6 positions (every message
    then refused by the node); the node itself already refused this configuration."""
    _fails(capsys, ["sim-node", "--scenario", "default", "--set", 'node.joint_names="a,b"'],
           "node.joint_names: 2 names for the robot's 6 joints")


# ----------------------------------------------------------------------------- camera_info
class _Pipe:
    """What the camera process sends the node (its ``conn``)."""

    def __init__(self) -> None:
        self.sent: list[tuple] = []

    def send(self, msg: tuple) -> None:
        self.sent.append(msg)


def _info(d: list[float], model: str = "plumb_bob"):
    from types import SimpleNamespace

    return SimpleNamespace(k=[600.0, 0, 319.5, 0, 600.0, 239.5, 0, 0, 1], d=d, width=640,
                           height=480, distortion_model=model)


def test_camera_info_the_node_cannot_use_is_refused():
    """The camera process (no bus: its handler of a CameraInfo message). A
    rational_polynomial CameraInfo with rational terms k4..k6 was cut to its first five
    coefficients (a wrong undistortion, without a word); a NaN coefficient became a stop
    for 'non-finite features' at the first image, naming the features, not the
    camera_info."""
    import numpy as np

    from vsasfm.ros2.camera_proc import _Camera
    from vsasfm.sim.config import load

    pipe = _Pipe()
    cam = _Camera(load(None, []), pipe, bytearray(8 * 6))
    cam._on_camera_info(_info([-0.1, 0.01, 0, 0, 0, 0.3, 0, 0], "rational_polynomial"))
    assert cam.K is None and pipe.sent[-1][0] == "reject"
    assert "k4..k6" in pipe.sent[-1][3] and "rational_polynomial" in pipe.sent[-1][3]
    cam._on_camera_info(_info([np.nan, 0, 0, 0, 0]))
    assert cam.K is None and pipe.sent[-1][0] == "reject" and "finite" in pipe.sent[-1][3]
    # the usable ones: rational_polynomial without its rational terms, plumb_bob
    cam._on_camera_info(_info([-0.1, 0.01, 0, 0, 0, 0, 0, 0], "rational_polynomial"))
    assert cam.K is not None and cam.dist is not None and list(cam.dist[:2]) == [-0.1, 0.01]
    cam._on_camera_info(_info([0.0] * 5))
    assert cam.dist is None and pipe.sent[-1][0] == "camera_info"


# ----------------------------------------------------------------------------- topics
@pytest.mark.parametrize("sets, key, other", [
    (['node.command_topic="/joint_states"'], "node.command_topic", "node.joint_states_topic"),
    (['node.image_topic="/camera/camera_info"'], "node.camera_info_topic", "node.image_topic"),
    (['node.state_topic="~/status"'], "node.state_topic", "node.status_topic"),
    (['node.enable_topic="/vsasfm/state"'], "node.enable_topic", "node.state_topic"),
    (['node.compressed=true', 'node.camera_info_topic="camera/image_raw/compressed"'],
     "node.camera_info_topic", "node.image_topic"),
])
def test_two_of_the_nodes_topics_the_same(sets, key, other, capsys):
    """Two topics of different messages configured as one: the node came up and then
    stopped with 'internal error: TypeError', or its camera process crashed in a loop
    (state on the status topic), or it ran silently (images on the camera_info topic)."""
    from vsasfm.errors import ConfigError
    from vsasfm.ros2.node import check_node_config
    from vsasfm.sim.config import load

    with pytest.raises(ConfigError, match=rf"{key}: .* is also {other}"):
        check_node_config(load(None, sets))
    argv = [x for s in sets for x in ("--set", s)]
    _fails(capsys, ["node", "--scenario", "default", *argv], key, other)


def test_sim_node_topics_the_same(capsys):
    _fails(capsys, ["sim-node", "--scenario", "default", "--set",
                    'node.command_topic="/camera/image_raw"'], "node.command_topic",
           "node.image_topic")


# ----------------------------------------------------------------------------- the bus
#: a Cyclone DDS configuration naming an interface this machine does not have (a user's
#: file from another computer): no participant can be made, nothing is sent anywhere
NO_SUCH_INTERFACE = ("<CycloneDDS><Domain><General><Interfaces><NetworkInterface "
                     "name=\"nonexist0\"/></Interfaces></General></Domain></CycloneDDS>")


def test_a_participant_that_cannot_be_made(monkeypatch):
    from vsasfm.errors import ConfigError
    from vsasfm.ros2.dds import Bus

    monkeypatch.setenv("CYCLONEDDS_URI", NO_SUCH_INTERFACE)
    with pytest.raises(ConfigError, match=r"CYCLONEDDS_URI.*domain 77"):
        Bus(77, "probe")


@pytest.mark.parametrize("cmd", ["node", "sim-node"])
def test_node_with_a_dds_configuration_that_fails(cmd, monkeypatch, capsys):
    """The node's camera process could not make its participant and ended; the node then
    failed with an EOFError traceback from the pipe (the sim-node: a DDSException)."""
    monkeypatch.setenv("CYCLONEDDS_URI", NO_SUCH_INTERFACE)
    _fails(capsys, [cmd, "--scenario", "default", "--duration", "5"], "CYCLONEDDS_URI",
           "cannot create a DDS participant")


def test_a_second_joint_state_publisher():
    """A gripper's driver on /joint_states beside the arm's: its messages (none of the
    robot's joints) were each rejected and counted (hundreds a second on ~/status, its
    'last_rejected' hiding any real one). Once the robot's joints have been seen they are
    another publisher's and skipped; before that, such a message is still rejected (the
    line that tells a user whose joint_names are all wrong what the topic holds)."""
    from vsasfm.ros2.safety import JointMatcher

    m = JointMatcher(["j1", "j2"])
    assert not m.other_publisher(["finger"])  # nothing matched yet: rejected, said
    m.extract(["j2", "j1"], [2.0, 1.0], [])
    assert m.other_publisher(["finger"]) and m.other_publisher([])
    assert not m.other_publisher(["j1", "finger"])  # some of the robot's: rejected
    assert not m.other_publisher(["j1", "j2"])
