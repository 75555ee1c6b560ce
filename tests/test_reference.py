"""The configuration reference (generated from the schema), `vsasfm config`, `vsasfm run
--scenario`, `vsasfm sweep --set` and the cold-cache note."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

import vsasfm.cli as cli
from vsasfm.campaign.schema import load_sweep, with_overrides
from vsasfm.sim.config import SCHEMA, ConfigError
from vsasfm.sim.reference import key_unit, reference_markdown, reference_rows, reference_text

ROOT = Path(__file__).resolve().parents[1]
SWEEP = ROOT / "configs" / "sweeps" / "robustness.toml"


def test_every_key_is_in_the_reference() -> None:
    rows = reference_rows()
    assert [(r["section"], r["key"]) for r in rows] == [
        (s, k) for s, keys in SCHEMA.items() for k in keys]
    md, txt = reference_markdown(), reference_text()
    for r in rows:
        assert f"| `{r['section']}.{r['key']}` |" in md
        assert txt.count(f"\n{r['section']}.{r['key']}  (") + txt.startswith(
            f"{r['section']}.{r['key']}  (") == 1
        for field in ("type", "default", "unit", "allowed", "doc"):
            assert r[field], (r["key"], field)


def test_units() -> None:
    assert key_unit("duration_s", SCHEMA["run"]["duration_s"]) == "s"
    assert key_unit("latency_ms", SCHEMA["sensing"]["latency_ms"]) == "ms"
    assert key_unit("control_hz", SCHEMA["run"]["control_hz"]) == "Hz"
    assert key_unit("px", SCHEMA["sensing"]["px"]) == "px"  # from "(px)" in its doc
    assert key_unit("k_p", SCHEMA["gains"]["k_p"]) == "1/s^2"  # explicit
    assert key_unit("case", SCHEMA["run"]["case"]) == ""


def test_the_docs_page_is_the_generators_output() -> None:
    """The site's reference page is generated at build time by the hook from the same
    function `vsasfm config --list --markdown` prints: it cannot drift from the schema."""
    spec = importlib.util.spec_from_file_location("hook", ROOT / "docs" / "hooks" / "reference.py")
    assert spec is not None and spec.loader is not None
    hook = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(hook)
    assert hook.page_content() == reference_markdown()
    assert not (ROOT / "docs" / hook.PAGE).exists()  # generated only, never a stale copy
    nav = (ROOT / "mkdocs.yml").read_text()
    assert hook.PAGE in nav


def test_config_list(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["config", "--list"]) == 0
    assert capsys.readouterr().out == reference_text()
    assert cli.main(["config", "--list", "--markdown"]) == 0
    assert capsys.readouterr().out == reference_markdown()
    assert cli.main(["config", "--list", "--scenario", "lateral"]) == 2
    assert "--list" in capsys.readouterr().err


def test_config_resolved(capsys: pytest.CaptureFixture[str]) -> None:
    import tomllib

    assert cli.main(["config", "--scenario", "lateral", "--set", "gains.k_p=0.2"]) == 0
    cfg = tomllib.loads(capsys.readouterr().out)
    assert cfg["gains"]["k_p"] == 0.2
    assert cli.main(["config", "--set", "gains.nope=1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "gains.nope" in err[0]


def test_run_scenario_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["run", "--scenario", "nope", "--out", str(tmp_path / "o")]) == 2
    assert "allowed: default" in capsys.readouterr().err
    cfg = tmp_path / "c.toml"
    cfg.write_text("")
    assert cli.main(["run", str(cfg), "--scenario", "default", "--out", str(tmp_path / "o")]) == 2
    assert "not both" in capsys.readouterr().err
    assert cli.main(["run", "--out", str(tmp_path / "o")]) == 2
    assert "--scenario" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


@pytest.mark.slow
def test_run_scenario(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "o"
    assert cli.main(["run", "--scenario", "lateral", "--set", "run.duration_s=0.2", "--set",
                     'sensing.mode="ideal"', "--out", str(out)]) == 0
    import tomllib

    cfg = tomllib.loads((out / "config.toml").read_text())
    lateral = tomllib.loads((cli.SCENARIO_DIR / "lateral.toml").read_text())
    assert cfg["scene"]["init_translation_m"] == lateral["scene"]["init_translation_m"]
    assert (out / "figures" / "fig4b_features.png").is_file()


def test_sweep_overrides() -> None:
    sw = load_sweep(with_overrides(SWEEP, ["sweep.n_runs=50", "base.sensing.noise_px=0.75",
                                           "domain.rotation_deg.z=[-1.0, 1.0]",
                                           "grid.gains.k_sigma=[0.5, 1.0]"]))
    assert sw.n_runs == 50
    assert sw.base_config["sensing"]["noise_px"] == 0.75
    assert sw.domain["rotation_deg"]["z"] == (-1.0, 1.0)
    assert sw.grid == (("gains.k_sigma", (0.5, 1.0)),)
    assert load_sweep(SWEEP).n_runs == 1000  # the file is untouched


@pytest.mark.parametrize("bad,msg", [("sweep.n_runs=0", "sweep.n_runs"),
                                     ("sweep.nope=1", "sweep.nope"),
                                     ("nope.x=1", "unknown table"),
                                     ("base.gains.k_p=-1", "gains.k_p"),
                                     ("n_runs=5", "expected section.key=value")])
def test_sweep_bad_override_exit_2(bad: str, msg: str, tmp_path: Path,
                                   capsys: pytest.CaptureFixture[str]) -> None:
    if importlib.util.find_spec("distributed") is None:
        pytest.skip("the campaign extra is not installed")
    out = tmp_path / "sw"
    assert cli.main(["sweep", str(SWEEP), "--set", bad, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and msg in err[0], err
    assert not out.exists()


def test_compile_note(monkeypatch: pytest.MonkeyPatch,
                      capsys: pytest.CaptureFixture[str]) -> None:
    """The CLI's note appears on the first compilation of a vsasfm kernel of the process
    (numba's compile event fires on a cache miss only), once, with an estimate."""
    import numba

    from vsasfm.core import cache

    monkeypatch.setattr(cache, "_noted", False)
    monkeypatch.setattr(cache, "_notifier", cache._notifier)
    cli._compile_note()
    assert capsys.readouterr().err == ""  # nothing compiled yet

    def probe(x: float) -> float:
        return x + 1.0

    probe.__module__ = "vsasfm.probe"
    c0 = cache.compile_seconds()
    assert numba.njit(probe)(1.0) == 2.0
    err = capsys.readouterr().err
    assert "compiling the kernels this command uses (about" in err and err.count("\n") == 1
    assert cache.compile_seconds() > c0
    assert numba.njit(probe)(2.0) == 3.0  # a second compilation: no second note
    assert capsys.readouterr().err == ""


def test_cache_is_keyed_by_content() -> None:
    """The kernels' cache folder is named after the content of the core's sources, not
    after their path: another checkout of the same source finds the same folder."""
    from vsasfm.core import cache, kernels

    assert cache.NUMBA_CACHE_DIR is not None
    assert Path(cache.NUMBA_CACHE_DIR).name.startswith(cache.source_hash())
    loc = cache.ContentLocator.from_function(kernels.f_m_pt.py_func,
                                             kernels.f_m_pt.py_func.__code__.co_filename)
    assert loc is not None and loc.get_cache_path() == cache.NUMBA_CACHE_DIR
    assert loc.get_source_stamp() == cache.source_hash()
    assert cache.ContentLocator.from_function(probe_outside, __file__) is None
    # and the kernels use it (the locator is installed before any kernel is decorated)
    assert isinstance(kernels.velocity_scale._cache._impl.locator, cache.ContentLocator)


def probe_outside() -> None:
    """A function outside :mod:`vsasfm.core` (left to numba's own locators)."""


def test_bad_override_text() -> None:
    with pytest.raises(ConfigError):
        with_overrides(SWEEP, ["sweep.n_runs.x=3"])
