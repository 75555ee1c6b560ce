"""Property: whatever is done to a valid configuration or sweep file
(types, values, keys, encodings, truncation) or to ``--set``, the command line answers with
exit 0, or exit 2 with exactly one line on stderr and nothing written; never a traceback.

CI-sized: a bounded number of examples; runs are cut to 20 ms of simulated time (the
mutated durations are checked by the loader as given, then the run is shortened), and a
sweep stops right after validation (planning and the cluster are not started).
"""

from __future__ import annotations

import contextlib
import io
import os
import tempfile
from pathlib import Path
from typing import Any

import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from vsasfm.cli import main  # noqa: E402
from vsasfm.sim import simulator  # noqa: E402

CONFIG = """[run]
case = "case1"
duration_s = 0.02
control_hz = 1000
command_hz = 100
log_hz = 100
[robot]
name = "gantry"
[scene]
z_star_m = 0.5
init_translation_m = [-0.1, -0.1, -0.15]
z_hat0_m = 0.2
[sensing]
mode = "ideal"
fps = 30.0
latency_ms = 10.0
margin_px = 0.0
[gains]
k_p = 0.16
k_sigma = 0.85
[observer]
alpha = 1500.0
"""

SWEEP = """[sweep]
name = "p"
n_runs = 2
seed = 1
cases = ["case1", "case0"]
batch_size = 2
retries = 0
[base]
run.duration_s = 0.02
sensing.mode = "ideal"
[domain]
translation_m = { x = [-0.02, 0.02], y = [-0.02, 0.02] }
rotation_deg = { z = [-5.0, 5.0] }
[grid]
"gains.k_sigma" = [0.5, 0.85]
"""

#: TOML values a key may be given (every type, edges, huge and tiny, non-finite).
VALUES = st.one_of(
    st.sampled_from(["0", "-1", "1e400", "-1e-320", "nan", "inf", "-inf", "true", '""',
                     '"x"', '"ideal"', '"camera"', '"mujoco"', '"free"', '"urdf"', "[]",
                     "[1, 2]", "[[1, 2, 3]]", "{ a = 1 }", "9" * 30, "1e300", "1e-300",
                     "100000", "0.0001", '"case0"', "[0.0, 0.0, 0.0]"]),
    st.integers(min_value=-(2**70), max_value=2**70).map(str),
    st.floats(allow_nan=False, allow_infinity=False).map(repr),
)
KEYS = st.sampled_from([
    "run.duration_s", "run.control_hz", "run.command_hz", "run.log_hz", "run.seed",
    "run.case", "run.stop_nu", "robot.name", "robot.plant", "scene.z_star_m",
    "scene.z_hat0_m", "scene.init_translation_m", "scene.home_q", "scene.target",
    "scene.points_m", "sensing.fps", "sensing.latency_ms", "sensing.width",
    "sensing.margin_px", "sensing.px", "gains.k_p", "gains.nu_T", "gains.k_sigma",
    "observer.alpha", "observer.h_mode", "run.nope", "nope.key"])


def _replace_value(text: str, key: str, value: str) -> str:
    """``text`` with ``key``'s line set to ``value`` (appended in its table if absent)."""
    sec, name = key.split(".", 1)
    lines = text.splitlines()
    for i, ln in enumerate(lines):
        if ln.split("=")[0].strip() == name:
            lines[i] = f"{name} = {value}"
            return "\n".join(lines) + "\n"
    return text + f"\n[{sec}]\n{name} = {value}\n"


@st.composite
def mutated(draw: Any, base: str, keys: Any) -> bytes:
    """A valid file mutated: values, keys, truncation, bytes, encodings."""
    text = base
    for _ in range(draw(st.integers(1, 3))):
        kind = draw(st.sampled_from(["value", "value", "delete", "truncate", "flip",
                                     "encoding", "garbage_line"]))
        if kind == "value":
            text = _replace_value(text, draw(keys), draw(VALUES))
        elif kind == "delete":
            lines = text.splitlines()
            del lines[draw(st.integers(0, len(lines) - 1))]
            text = "\n".join(lines) + "\n"
        elif kind == "truncate":
            text = text[:draw(st.integers(0, len(text)))]
        elif kind == "flip":
            i = draw(st.integers(0, max(0, len(text) - 1)))
            text = text[:i] + draw(st.sampled_from(list("[]{}=\"'#.,\\\x00\x7f\u00e9\n"))) \
                + text[i + 1:]
        elif kind == "garbage_line":
            text += draw(st.text(max_size=30)) + "\n"
        else:
            return draw(st.sampled_from([text.encode("utf-16"), text.encode("latin-1",
                                         "replace") + b"\xe9\xff", b"\x00\x01\x02" + text
                                         .encode()]))
    return text.encode("utf-8", "surrogatepass")


@pytest.fixture(scope="module", autouse=True)
def short_runs() -> Any:
    """Runs shortened to 20 ms after validation (the loader saw the mutated duration)."""
    real = simulator.simulate

    def short(cfg: Any, *a: Any, **k: Any) -> Any:
        from vsasfm.sim.config import merge, typed

        d = typed(cfg).to_dict()
        if d["run"]["duration_s"] > 0.02:
            d = merge(d, {"run": {"duration_s": 0.02}})
        return real(d, *a, **k)

    mp = pytest.MonkeyPatch()
    mp.setattr(simulator, "simulate", short)
    mp.setattr("vsasfm.experiments.paper.simulate", short)
    # the figures are not under test here
    mp.setattr("vsasfm.experiments.figures.run_figures", lambda d, notes=None, *a, **k: [])
    mp.setattr("vsasfm.cli._figure_pool", lambda parallel=True: contextlib.nullcontext())
    yield
    mp.undo()


class _Validated(BaseException):
    """Raised where a sweep would start planning: its input was accepted."""


def _cli(argv: list[str]) -> tuple[int, list[str]]:
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        rc = main(argv)
    return rc, [ln for ln in err.getvalue().splitlines() if ln.strip()]


def _check(rc: int, err: list[str], folder: Path, before: list[str], out: Path) -> None:
    assert rc in (0, 2), (rc, err)
    if rc == 2:
        assert len(err) == 1 and err[0].startswith("vsasfm: error: "), err
        assert sorted(os.listdir(folder)) == before  # nothing written
        assert not out.exists()


SETTINGS = settings(max_examples=100, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow])


@pytest.mark.slow
@SETTINGS
@given(data=mutated(CONFIG, KEYS))
def test_mutated_config_file(data: bytes) -> None:
    with tempfile.TemporaryDirectory() as d:
        folder = Path(d)
        (folder / "c.toml").write_bytes(data)
        out = folder / "out"
        rc, err = _cli(["run", str(folder / "c.toml"), "--out", str(out)])
        _check(rc, err, folder, ["c.toml"], out)
        if rc == 0:
            assert (out / ".vsasfm.json").is_file() and (out / "summary.json").is_file()


@pytest.mark.slow
@SETTINGS
@given(key=KEYS, value=VALUES, junk=st.text(max_size=12))
def test_mutated_set(key: str, value: str, junk: str) -> None:
    with tempfile.TemporaryDirectory() as d:
        folder = Path(d)
        (folder / "c.toml").write_text(CONFIG)
        out = folder / "out"
        for setting in (f"{key}={value}", f"{key}{junk}", junk):
            rc, err = _cli(["run", str(folder / "c.toml"), "--set", setting, "--out",
                            str(out)])
            _check(rc, err, folder, ["c.toml"], out)
            if rc == 0:
                import shutil

                shutil.rmtree(out)


SWEEP_KEYS = st.sampled_from([
    "sweep.name", "sweep.n_runs", "sweep.seed", "sweep.cases", "sweep.batch_size",
    "sweep.retries", "sweep.success_nu_ratio", "sweep.max_redraws", "sweep.nope",
    "base.run", "domain.translation_m", "domain.rotation_deg", "grid.x", "nope.x"])


@SETTINGS
@given(data=mutated(SWEEP, SWEEP_KEYS))
def test_mutated_sweep_file(data: bytes) -> None:
    from vsasfm.campaign import driver

    def stop(*a: Any, **k: Any) -> None:
        raise _Validated

    mp = pytest.MonkeyPatch()
    mp.setattr(driver, "plan", stop)
    try:
        with tempfile.TemporaryDirectory() as d:
            folder = Path(d)
            (folder / "s.toml").write_bytes(data)
            out = folder / "out"
            try:
                rc, err = _cli(["sweep", str(folder / "s.toml"), "--out", str(out),
                                "--workers", "1"])
            except _Validated:
                rc, err = 0, []
            _check(rc, err, folder, ["s.toml"], out)
            assert not out.exists()  # nothing is written before the plan
    finally:
        mp.undo()
