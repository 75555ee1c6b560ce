"""RunLogger (a real robot's run in the simulator's trace format) and `vsasfm plot` on what the
data support; the figures never switch matplotlib's backend."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import vsasfm
from vsasfm.cli import main
from vsasfm.control import Gains, SecondOrderController
from vsasfm.experiments import figures as F
from vsasfm.experiments.io import load_run
from vsasfm.experiments.logger import RunLogger, logged_columns
from vsasfm.loop import ServoLoop
from vsasfm.sim.config import load
from vsasfm.sim.engines.stepped import simulate_stepped
from vsasfm.sim.scene import build_scene
from vsasfm.sim.types import trace_columns


def test_logged_columns_are_the_simulators() -> None:
    full = trace_columns(4, 6)
    assert logged_columns(4, 6, True, True) == full
    some = logged_columns(4, 6, False, False)
    assert some == [c for c in full if c in some]  # an ordered subset, same names
    for c in ("nu", "z_norm", "x0", "y3", "chi0", "px", "az"):
        assert c not in some
    for c in ("t", "nu_meas", "phase", "xm0", "chi_hat3", "q5", "qd0", "vel_scale"):
        assert c in some


class _LoggedLoop(ServoLoop):
    """The simulator's loop with a RunLogger recording every tick as a real loop would."""

    cmd_every = 10

    def tick(self, t, s_meas, q, q_dot, chi_true=None, **kw):  # type: ignore[override]
        out = super().tick(t, s_meas, q, q_dot, chi_true=chi_true, **kw)
        k = getattr(self, "_k", 0)
        self._k = k + 1
        sent = out.q_dot_cmd if k % self.cmd_every == 0 else q_dot
        self.log.record(q, s_meas, s_true=s_meas, chi_true=chi_true,
                        wMc=self.robot.camera_pose(q), q_dot_sent=sent)
        return out


def _logged_sim(ground_truth: bool = True, every: int = 1):
    cfg = load(overrides=['sensing.mode="ideal"', "run.duration_s=0.6", "run.log_hz=1000",
                          'run.engine="reference"'], profile="paper")
    scene = build_scene(cfg)
    loop = _LoggedLoop(scene.robot, scene.s_star,
                       SecondOrderController(Gains(), "three_phase"), z_hat0=0.2)
    loop.log = RunLogger(loop, every=every, ground_truth=ground_truth, world_pose=ground_truth)
    res = simulate_stepped(cfg, scene=scene, loop=loop)
    return res, loop.log


def test_logger_trace_equals_the_simulators() -> None:
    """Fed what the simulator knows, the logger writes the simulator's trace, bit for bit."""
    res, log = _logged_sim()
    tr = log.trace()
    assert list(tr) == list(res.trace)
    for c in tr:
        np.testing.assert_array_equal(tr[c], res.trace[c], err_msg=c)
    s = log.summary()
    for k in ("nu0", "n_ticks", "t_end_s", "singular_mu_max", "velocity_scale_min"):
        assert s[k] == res.summary[k], k
    assert s["case"] == "case1" and s["writer"] == "RunLogger"


def test_logger_decimates_and_keeps_the_last_row() -> None:
    res, log = _logged_sim(every=7)
    n = len(res.trace["t"])
    idx = list(range(0, n, 7))
    if idx[-1] != n - 1:
        idx.append(n - 1)
    np.testing.assert_array_equal(log.trace()["t"], res.trace["t"][idx])


def test_logger_folder_without_truth(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    res, log = _logged_sim(ground_truth=False)
    log.metadata["robot"] = "afma6"
    log.save(tmp_path / "real", end_reason="completed")
    tr, summ, cfg = load_run(tmp_path / "real")
    assert "nu" not in tr and "z_norm" not in tr and "px" not in tr
    np.testing.assert_allclose(tr["nu_meas"], res.trace["nu_meas"], rtol=1e-9)  # %.10g
    assert summ["nu0"] == res.trace["nu_meas"][0]
    assert "z_settle_s" not in summ and summ["nu_final"] == res.trace["nu_meas"][-1]
    assert cfg["gains"]["k_p"] == Gains().k_p and cfg["run"]["case"] == "case1"
    meta = json.loads((tmp_path / "real" / "metadata.json").read_text())
    assert meta["user"] == {"robot": "afma6"} and meta["columns"] == list(tr)
    assert main(["plot", str(tmp_path / "real")]) == 0
    out = capsys.readouterr().out
    figs = {p.stem for p in (tmp_path / "real" / "figures").glob("*.png")}
    assert figs == {"fig2_nu", "fig4b_features"}
    assert out.count("fig3_z: not drawn, no ground truth") == 1
    assert out.count("fig4a_trajectory: not drawn, no world pose") == 1


def test_logger_rejects_bad_input() -> None:
    scene = build_scene(load(profile="paper"))
    loop = ServoLoop(scene.robot, scene.s_star, profile="paper")
    with pytest.raises(ValueError, match="every"):
        RunLogger(loop, every=0)
    with pytest.raises(ValueError, match="intrinsics"):
        RunLogger(loop, intrinsics={"fx": 600.0})
    log = RunLogger(loop, ground_truth=True)
    s0 = scene.features(scene.robot.camera_pose(scene.q0))[0]
    loop.tick(0.0, s0, scene.q0, np.zeros(6))
    with pytest.raises(ValueError, match="s_true"):
        log.record(scene.q0, s0)
    with pytest.raises(ValueError, match=r"q: expected shape \(6,\)"):
        RunLogger(loop).record(np.zeros(5))
    with pytest.raises(ValueError, match="s_meas: expected shape"):
        RunLogger(loop).record(scene.q0, np.zeros((3, 2)))
    with pytest.raises(ValueError, match="end_reason"):
        RunLogger(loop).summary("crashed")


def test_top_level_names_are_lazy() -> None:
    assert vsasfm.RunLogger is RunLogger and vsasfm.ServoLoop is ServoLoop
    code = ("import sys, vsasfm; print(int('vsasfm.loop' in sys.modules), "
            "int('numba' in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.split()
    assert out == ["0", "0"]


def test_logger_does_not_import_the_simulator() -> None:
    code = ("import sys; import vsasfm.experiments.logger; "
            "print(sorted(m for m in sys.modules if m.startswith(('vsasfm.sim.',"
            " 'vsasfm.vision', 'vsasfm.campaign'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    # sim.config validates AprilTag keys with vision.tags (NumPy only) and reads the
    # profiles' and the targets' tables (sim.profiles, sim.target_defaults, no imports): no
    # simulator, no engine, no renderer, no OpenCV / MuJoCo
    assert set(eval(out)) <= {"vsasfm.sim.config", "vsasfm.sim.types", "vsasfm.sim.profiles",
                              "vsasfm.sim.target_defaults", "vsasfm.vision",
                              "vsasfm.vision.intrinsics", "vsasfm.vision.tags"}
    assert "vsasfm.sim.config" in eval(out)


@pytest.mark.slow
def test_figures_keep_the_users_matplotlib_backend(tmp_path: Path) -> None:
    code = f"""
import sys, matplotlib
matplotlib.use("svg")
import numpy as np
from vsasfm.experiments import figures
from vsasfm.campaign import report  # noqa: F401
t = np.linspace(0, 1, 20)
figures.fig2_nu({{"case1": {{"t": t, "nu": 1 - t}}}}, __import__("pathlib").Path({str(tmp_path)!r}))
print(matplotlib.get_backend(), int("matplotlib.pyplot" in sys.modules))
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.split()
    assert out == ["svg", "0"]
    assert (tmp_path / "fig2_nu.png").is_file()


# ----------------------------------------------------------------------------- figure fixes
@pytest.fixture
def drawn(monkeypatch: pytest.MonkeyPatch) -> dict:
    """The figures drawn, by name, instead of written."""
    out: dict = {}

    def save(fig, _dir, name, _formats=None):
        out[name] = fig
        return [Path(name)]

    monkeypatch.setattr(F, "_save", save)
    return out


def _toy_trace(n: int = 200) -> dict:
    t = np.linspace(0.0, 20.0, n)
    tr = {"t": t, "nu": np.exp(-t), "z_norm": np.exp(-0.5 * t), "phase": np.ones(n),
          "delta_sq": np.where(t < 1.0, 1.0, 1e-3) * np.exp(-0.1 * t)}
    for i in range(4):
        tr[f"x{i}"], tr[f"y{i}"] = 0.1 * i + 0.0 * t, 0.1 + 0.0 * t
    return tr


def test_fig3_draws_a_case0_run(drawn: dict) -> None:
    F.fig3_z({"case0": _toy_trace()}, Path("."), order=("case0",))
    ax = drawn["fig3_z"].axes[0]
    assert len(ax.lines) == 1 and "not used" in ax.lines[0].get_label()


def test_fig4b_desired_markers_and_title(drawn: dict) -> None:
    tr = _toy_trace()
    intr = dict(width=640, height=480, px=600.0, py=600.0, u0=319.5, v0=239.5)
    F.fig4b_features(tr, Path("."), intr, None, name="case0")
    ax = drawn["fig4b_features"].axes[0]
    assert "desired" not in ax.get_title() and "case 0" in ax.get_title()
    assert not [ln for ln in ax.lines if ln.get_marker() == "*"]
    star = np.array([[0.1, 0.1]] * 4)
    F.fig4b_features(tr, Path("."), intr, star, name="case0")
    ax = drawn["fig4b_features"].axes[0]
    marks = [ln for ln in ax.lines if ln.get_marker() == "*"]
    assert len(marks) == 4 and "* desired" in ax.get_title()
    assert marks[0].get_xdata()[0] == pytest.approx(319.5 + 60.0)


def test_fig4a_title_names_the_run(drawn: dict) -> None:
    tr = _toy_trace()
    for c in ("px", "py", "pz", "ax", "ay", "az"):
        tr[c] = np.linspace(0, 1, len(tr["t"]))
    F.fig4a_trajectory(tr, Path("."), name="case2")
    assert "case 2" in drawn["fig4a_trajectory"].axes[0].get_title()


def test_fig5b_y_range_is_the_windows(drawn: dict) -> None:
    tr = _toy_trace()
    F.fig5({"case1": tr}, {"case1": {"t_phase2_s": 8.0, "t_phase3_s": 9.0}}, Path("."))
    ax = drawn["fig5b_delta"].axes[0]
    lo, hi = ax.get_xlim()
    sel = (tr["t"] >= lo) & (tr["t"] <= hi)
    top = float(np.max(np.sqrt(tr["delta_sq"][sel])))
    assert ax.get_ylim()[1] == pytest.approx(1.15 * top)  # not the t = 0 value (~1)


def test_own_loop_example_logs_a_plottable_run(tmp_path: Path) -> None:
    import importlib.util

    path = Path(__file__).resolve().parents[1] / "examples" / "own_loop.py"
    spec = importlib.util.spec_from_file_location("own_loop_log", path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    mod.main(duration_s=1.0, out_dir=str(tmp_path / "log"))
    tr, summ, _ = load_run(tmp_path / "log")
    assert len(tr["t"]) == 101 and tr["t"][-1] == 1.0 and summ["writer"] == "RunLogger"
    assert main(["plot", str(tmp_path / "log")]) == 0


def test_logger_config_is_a_valid_partial_configuration() -> None:
    """The sections the logger writes are the schema's (keys, types, allowed values): merged
    into the defaults they validate, and they carry the loop's strategy and switch."""
    from vsasfm.cli import SCENARIO_DIR
    from vsasfm.experiments.logger import RunLogger
    from vsasfm.sim.config import defaults, load, merge
    from vsasfm.sim.engines.setup import make_loop
    from vsasfm.sim.scene import build_scene

    cfg = load(SCENARIO_DIR / "default.toml", ['active.strategy="normalized"'], profile="paper")
    loop = make_loop(cfg, build_scene(cfg))
    part = RunLogger(loop).config()
    merged = merge(defaults("paper"), part)
    assert merged["active"]["strategy"] == "normalized"
    assert merged["switching"]["estimation_aware"] is False
    assert merged["gains"]["k_d1"] == cfg["gains"]["k_d1"]
