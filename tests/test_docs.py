"""Every code snippet and command of the documentation runs.

Each fenced block of ``docs/**/*.md`` and ``README.md`` is found here by its page and its
first line, and either run or listed with the reason it cannot run on a test machine
(installing packages, a Dask cluster on other hosts): a new block that is in neither list
fails :func:`test_every_block_is_planned`.

- ``python`` blocks run with the names they leave to the reader (``camera``,
  ``robot_driver``, ``n_ticks``, ``MyRobot``, ...) bound to a simulated rig: a gantry or a
  translating camera in front of the paper's square, a kinematic plant;
- ``toml`` blocks are written to the file their command line uses and loaded (a
  configuration, a sweep or a sequence description);
- commands: each ``vsasfm ...`` line runs in-process (``vsasfm.cli.main``) in a temporary
  folder with exit code 0; the long ones (every ``paper`` of another sensing than ideal,
  rendered images) with ``run.duration_s`` shortened, since what they produce is checked by
  their own tests; the own-target how-to runs as written and its stated result is checked.
"""

from __future__ import annotations

import re
import shlex
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from vsasfm import cli

ROOT = Path(__file__).resolve().parents[1]
PAGES = sorted((ROOT / "docs").rglob("*.md")) + [ROOT / "README.md"]

#: blocks not run, with why (page, first line)
NOT_RUN = {
    ("docs/quickstart.md", 'pip install "vsasfm[all]"'): "installs the package",
    ("docs/howto/dask.md", 'pip install "vsasfm[campaign]"'): "installs the package",
    ("docs/howto/own-robot.md", 'pip install "vsasfm[robots]"'): "installs the package",
    ("docs/howto/dask.md", "dask scheduler"): "a Dask cluster on other hosts",
    ("docs/robustness/report.md", "{"): "a record of the sweep's output (data, not a command)",
    ("README.md", 'python3 -m pytest -q -n auto --dist loadfile -m "not slow"'):
        "the test suite itself",
    ("docs/howto/ros2.md", "pip install 'vsasfm[ros]'"): "installs the package",
    ("docs/bags.md", "vsasfm estimate run.bag"): "a user's ROS 1 bag (tests/test_bags.py "
                                                 "writes and estimates one)",
    ("docs/howto/own-robot.md", "vsasfm run my_arm.toml"): "a user's arm (the [robot] block "
        "above is loaded; tests/test_urdf_ros.py runs the arms of example-robot-data)",
    ("docs/howto/ros2.md", "vsasfm track my_camera.toml"): "a user's video and twists "
        "(tests/test_track.py tracks a recorded MP4 and compares with estimate)",
    ("docs/output_folders.md", "from vsasfm.outdir import output_folder"): "the pattern of a "
        "command's body (tests/test_fault_injection.py exercises the API)",
    ("docs/viewing.md", "python3 examples/mcap_snapshot.py"): "reads the MCAP of the block "
        "above (tests/test_viewer.py reads an export back)",
    ("docs/viewing.md", "vsasfm run --scenario default --set sensing.mode=image --out out/run "
                        "--rrd"): "the rerun extra (not in all)",
}


def _blocks() -> list[tuple[str, str, str, str]]:
    out = []
    for p in PAGES:
        text = p.read_text(encoding="utf-8")
        for m in re.finditer(r"^```(\w*)\n(.*?)^```", text, re.S | re.M):
            body = m.group(2)
            first = body.strip().split("\n")[0]
            out.append((str(p.relative_to(ROOT)), m.group(1), first, body))
    return out


BLOCKS = _blocks()


def _key(page: str, first: str) -> tuple[str, str]:
    for (pg, start) in (*NOT_RUN, *RUN):
        if pg == page and first.startswith(start):
            return pg, start
    return page, first


def _commands(body: str) -> list[list[str]]:
    """The ``vsasfm`` command lines of a shell block (comments dropped, ``\\`` joined)."""
    lines = body.replace("\\\n", " ").split("\n")
    out = []
    for ln in lines:
        ln = ln.split(" #")[0].strip()
        if ln.startswith("vsasfm "):
            out.append(shlex.split(ln)[1:])
    return out


# ----------------------------------------------------------------------------- the rig
class _Rig:
    """A gantry (or a translating camera) in front of the paper's square, 1 kHz."""

    def __init__(self) -> None:
        from vsasfm.sim.config import load
        from vsasfm.sim.scene import build_scene

        self.cfg = load(ROOT / "src/vsasfm/configs/default.toml", ['sensing.mode="ideal"'])
        self.scene = build_scene(self.cfg)
        self.robot = self.scene.robot
        self.q = np.array(self.scene.q0, dtype=float)
        self.qd = np.zeros(self.robot.n_dof)
        self.k = 0

    # the camera
    def features(self) -> np.ndarray:
        return self.scene.features(self.robot.camera_pose(self.q))[0]

    def new_frame(self) -> bool:
        return self.k % 33 == 0

    def age(self) -> float:
        return 0.0

    # the robot driver
    def read(self) -> tuple[np.ndarray, np.ndarray]:
        return self.q.copy(), self.qd.copy()

    def send_velocity(self, v: np.ndarray) -> None:
        self.qd = np.asarray(v, dtype=float).copy()

    def step(self) -> None:
        self.q = self.robot.integrate(self.q, self.qd, 1e-3)
        self.k += 1


class _TickingCamera:
    """The rig's camera, the plant advanced by one tick at each ``new_frame`` question (the
    snippets ask it once per tick)."""

    def __init__(self, rig: _Rig) -> None:
        self.rig = rig
        self.started = False

    def features(self) -> np.ndarray:
        return self.rig.features()

    def new_frame(self) -> bool:
        if self.started:
            self.rig.step()
        self.started = True
        return self.rig.new_frame()

    def age(self) -> float:
        return 0.0


class _MovingCamera:
    """A camera translating at 5 cm/s along x in front of four points (the estimator)."""

    def __init__(self) -> None:
        self.P = np.array([[-0.1, -0.1, 0.6], [0.1, -0.1, 0.65], [0.1, 0.1, 0.7],
                           [-0.1, 0.1, 0.62]])
        self.v = np.array([0.05, 0.0, 0.0])
        self.k = -1

    def features(self) -> np.ndarray:
        P = self.P - self.v * self.k * 1e-3
        return P[:, :2] / P[:, 2:]

    def new_frame(self) -> bool:
        self.k += 1
        return self.k % 33 == 0

    def twist(self) -> np.ndarray:
        return np.concatenate([self.v, np.zeros(3)])


def _python_namespace(page: str, tmp: Path) -> dict[str, Any]:
    ns: dict[str, Any] = {"__name__": "__docs__"}
    if page.endswith("estimator.md"):
        cam = _MovingCamera()
        ns.update(camera=cam, camera_twist=cam.twist, n_ticks=3000)
        return ns
    rig = _Rig()
    cam = _TickingCamera(rig)
    ns.update(camera=cam, robot_driver=rig, n_ticks=3000, robot=rig.robot,
              s_star=rig.scene.s_star, s_first_frame=rig.features(), q=rig.q)
    if page.endswith("guide.md"):  # the loop's body, three seconds of it
        state = {"k": 0}

        def running() -> bool:
            state["k"] += 1
            return state["k"] <= 3000

        class _Run:
            def __bool__(self) -> bool:
                return running()

        ns.update(running=_Run(), new_frame=True, t=0.0, q_dot=rig.qd, tick=0)
    if page.endswith("own-robot.md"):
        from vsasfm.robots import Afma6

        class MyRobot(Afma6):  # a user's class: kinematics called per tick, not compiled
            camera_kinematics_into = None

            def __init__(self) -> None:
                super().__init__()

        ns["MyRobot"] = MyRobot
        (tmp / "my_scene.toml").write_text('[run]\nduration_s = 2.0\n[sensing]\nmode = "ideal"\n')
    return ns


# ----------------------------------------------------------------------------- files
def _files(tmp: Path) -> None:
    """The files the commands of the pages name, as a user would have them."""
    (tmp / "my_config.toml").write_text('[sensing]\nmode = "ideal"\n')
    (tmp / "my.toml").write_text('[run]\ncase = "case1"\n')
    shutil.copy(ROOT / "src/vsasfm/configs/calibration/wide_lens.yaml", tmp / "my_camera.yaml")
    urdf = (ROOT / "src/vsasfm/robots/urdf/panda.urdf").read_text()
    tool = ('<link name="tool0"/><joint name="tool0_joint" type="fixed"><parent link="flange"/>'
            '<child link="tool0"/><origin xyz="0 0 0" rpy="0 0 0"/></joint></robot>')
    (tmp / "my_arm.urdf").write_text(urdf.replace("</robot>", tool))
    (tmp / "configs" / "sweeps").mkdir(parents=True)
    shutil.copy(ROOT / "configs/sweeps/robustness.toml", tmp / "configs/sweeps")


#: what each runnable block is written to (toml) or whether its commands are shortened
RUN: dict[tuple[str, str], dict[str, Any]] = {
    ("docs/howto/own-target.md", "# my_target.toml"): {"file": "my_target.toml"},
    ("docs/howto/own-target.md", "vsasfm run my_target.toml"): {"check": "own_target"},
    ("docs/howto/own-robot.md", "[robot]"): {"file": "my_arm.toml"},
    ("docs/howto/own-robot.md", "from vsasfm.sim.config import load"): {},
    ("docs/howto/dask.md", "[sweep]"): {"file": "my_sweep.toml", "kind": "sweep"},
    ("docs/sequences.md", "[sequence]"): {"kind": "sequence"},
    ("docs/howto/estimator.md", "import numpy as np"): {},
    ("docs/howto/own-loop.md", "import numpy as np"): {},
    ("docs/howto/own-loop.md", "vsasfm plot out/robot_run_1"): {},
    ("docs/howto/own-loop.md", "from vsasfm.control.gains import EstimationAwareSwitch"): {
        "after": "own-loop"},
    ("docs/guide.md", "from vsasfm.control import Gains"): {},
    ("docs/guide.md", "vsasfm paper --sensing image"): {"short": True},
    ("docs/lens.md", "vsasfm paper --sensing camera"): {"short": True},
    ("docs/sequences.md", "vsasfm record --scenario default"): {"short": True},
    ("docs/quickstart.md", "vsasfm paper --out out/paper"): {"short": True},
    ("docs/quickstart.md", "vsasfm run --scenario default"): {"short": True},
    ("docs/quickstart.md", "from vsasfm.sim.config import load"): {},
    ("README.md", 'pip install -e ".[all]"'): {"short": True},  # its vsasfm lines
    ("docs/features.md", "[scene]"): {"file": "sphere.toml"},
    ("docs/viewing.md", "vsasfm run --scenario default --set sensing.mode=image --out out/run "
                        "--mcap"): {"short": True},
}
SLOW = {("docs/guide.md", "vsasfm paper --sensing image"),
        ("docs/howto/own-target.md", "vsasfm run my_target.toml"),
        ("docs/quickstart.md", "vsasfm run --scenario default"),
        ("docs/lens.md", "vsasfm paper --sensing camera"),
        ("docs/sequences.md", "vsasfm record --scenario default"),
        ("docs/quickstart.md", "vsasfm paper --out out/paper"),
        ("README.md", 'pip install -e ".[all]"'),
        ("docs/viewing.md", "vsasfm run --scenario default --set sensing.mode=image --out out/run "
                            "--mcap")}


def test_every_block_is_planned() -> None:
    keys = {_key(p, f) for p, _l, f, _b in BLOCKS}
    missing = sorted(k for k in keys if k not in RUN and k not in NOT_RUN)
    assert not missing, f"a documentation block is neither run nor listed: {missing}"
    stale = sorted(k for k in (*RUN, *NOT_RUN) if k not in keys)
    assert not stale, f"listed blocks no longer in the pages: {stale}"


def _short(argv: list[str]) -> list[str]:
    """A command with its simulated time shortened (1 s)."""
    if argv[0] in ("paper", "run", "record"):
        return [*argv, "--set", "run.duration_s=1.0"]
    return argv


def _block(page: str, start: str) -> str:
    for p, _l, f, b in BLOCKS:
        if p == page and f.startswith(start):
            return b
    raise KeyError((page, start))


def _run_block(key: tuple[str, str], tmp: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    page, start = key
    plan = RUN[key]
    body = _block(page, start)
    lang = next(lg for p, lg, f, _b in BLOCKS if p == page and f.startswith(start))
    monkeypatch.chdir(tmp)
    _files(tmp)
    if lang == "toml":
        import tomllib

        data = tomllib.loads(body)
        if plan.get("kind") == "sweep":
            from vsasfm.campaign.schema import load_sweep

            (tmp / plan["file"]).write_text(body)
            load_sweep(tmp / plan["file"])
        elif plan.get("kind") == "sequence":
            assert data["sequence"]["format"] == "vsasfm-sequence"
        else:
            from vsasfm.sim.config import load

            (tmp / plan["file"]).write_text(body)
            load(tmp / plan["file"])
        return
    if lang == "python":
        ns = _python_namespace(page, tmp)
        if "after" in plan:  # a continuation of the page's first snippet
            exec(compile(_block(page, "import numpy as np"), page, "exec"), ns)
        exec(compile(body, page, "exec"), ns)
        return
    # commands
    if key[0] == "docs/howto/own-loop.md":  # plots the folder the page's loop saved
        exec(compile(_block(page, "import numpy as np"), page, "exec"),
             _python_namespace(page, tmp))
    if key[0] == "docs/howto/own-target.md":
        (tmp / "my_target.toml").write_text(_block(page, "# my_target.toml"))
    for argv in _commands(body):
        if argv[0] == "estimate" and not (tmp / argv[1]).exists():
            continue  # needs the sequence the record line above wrote (it did, unless skipped)
        assert cli.main(_short(argv) if plan.get("short") else argv) == 0, argv
    if plan.get("check") == "own_target":
        import json

        s = json.loads((tmp / "out/six_points/summary.json").read_text())
        # what the page says: the robust profile completes, nu from 0.75 to 0.05 % of it
        assert s["end_reason"] in ("completed", "converged"), s["end_reason"]
        assert s["nu_final"] < 1e-3 * s["nu0"], (s["nu_final"], s["nu0"])


@pytest.mark.parametrize("key", sorted(k for k in RUN if k not in SLOW), ids=lambda k: "|".join(k))
def test_block_runs(key: tuple[str, str], tmp_path: Path,
                    monkeypatch: pytest.MonkeyPatch) -> None:
    _run_block(key, tmp_path, monkeypatch)


@pytest.mark.slow
@pytest.mark.parametrize("key", sorted(SLOW), ids=lambda k: "|".join(k))
def test_long_block_runs(key: tuple[str, str], tmp_path: Path,
                         monkeypatch: pytest.MonkeyPatch) -> None:
    _run_block(key, tmp_path, monkeypatch)
