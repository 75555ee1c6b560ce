"""The ROS 2 commands with a user's mistakes in their configuration or options: one line,
exit 2, before any DDS participant is made (nothing here opens the bus)."""

from __future__ import annotations

import pytest

pytest.importorskip("cyclonedds")

from vsasfm.cli import main  # noqa: E402


def _fails(capsys, argv: list[str], *needles: str) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    for n in needles:
        assert n in err, err


@pytest.mark.parametrize("cmd", ["node", "sim-node"])
def test_duration_must_be_finite(cmd, capsys):
    """``--duration inf`` passed the check (> 0) and ended in ``time.sleep(inf)``:
    OverflowError, a traceback, after the node had started."""
    for v in ("inf", "nan", "-1"):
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
