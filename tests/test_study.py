"""`vsasfm study`: the study files, their validation, the reduced study end to end, the page
generated from the data (never typed by hand), the output-folder rules."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from vsasfm.cli import main
from vsasfm.errors import ConfigError
from vsasfm.experiments.metrics import motion_metrics
from vsasfm.study.analysis import fmt, statements
from vsasfm.study.driver import check_out, publish, report_only, run_study
from vsasfm.study.report import PAGE_MARKER, read_rows, render
from vsasfm.study.spec import find_study, load_study, schema_has

ROOT = Path(__file__).resolve().parents[1]
FINDINGS = ROOT / "configs" / "studies" / "findings.toml"


def _mini(**part) -> dict:
    p = {"name": "p", "kind": "claims", "cases": ["case0"], **part}
    return {"study": {"name": "mini"}, "part": [p]}


# ----------------------------------------------------------------------------- the files
def test_shipped_study_files_load_and_validate():
    files = sorted((ROOT / "configs" / "studies").glob("*.toml"))
    assert FINDINGS in files
    for f in files:
        for reduced in (False, True):
            st = load_study(f, reduced=reduced)
            assert st.running_parts()
            for part in st.running_parts():
                for point in part.points():
                    part.config_at(point)  # every point is a valid run configuration
    st = load_study(FINDINGS)
    assert st.page == ROOT / "docs" / "findings.md"
    assert st.figures == ROOT / "docs" / "figures_findings"
    assert st.template is not None and st.template.is_file()
    strategies = next(p for p in st.parts if p.name == "strategies")
    # the strategy dimension is present, guarded by `requires`: it runs once the key exists
    assert strategies.requires == ("active.strategy",)
    assert bool(strategies.skipped) == (not schema_has("active.strategy"))
    assert find_study("findings").resolve() == FINDINGS.resolve()


def test_reduced_form_shrinks_every_part():
    full, red = load_study(FINDINGS), load_study(FINDINGS, reduced=True)
    for a, b in zip(full.running_parts(), red.running_parts(), strict=True):
        assert len(b.points()) <= len(a.points())
        assert all(len(d.values) <= 2 for d in b.dims)
        assert b.base["run"]["duration_s"] <= 6.0
        if a.starts:
            assert b.starts["n_runs"] <= 2 < a.starts["n_runs"]


@pytest.mark.parametrize(("part", "needle"), [
    ({"dims": {"gains.k_foo": [1.0]}}, 'part.p.dims."gains.k_foo": unknown key'),
    ({"dims": {"gainz.k_p": [1.0]}}, "unknown section 'gainz'"),
    ({"dims": {"gains.k_sigma": [-1.0]}}, "gains.k_sigma: -1.0 is not allowed"),
    ({"dims": {"gains.k_sigma": [1.0, 1.0]}}, "duplicate values"),
    ({"dims": {"gains.k_sigma[0]": [1.0]}}, "[i] and * apply to list-of-number keys"),
    ({"dims": {"scene.init_rotation_deg[3]": [1.0]}}, "index 3 out of range"),
    ({"dims": {"run.case": ["case1"]}}, "cannot be a dimension"),
    ({"base": {"gains": {"k_p": "x"}}}, "part.p.base.gains.k_p: expected a number"),
    ({"kind": "nope"}, "part.p.kind: 'nope' is not allowed"),
    ({"cases": ["case9"]}, "part.p.cases"),
    ({"starts": {"n_runs": 0}}, "part.p.starts.n_runs"),
    ({"starts": {"n_runs": 2, "rotation_deg": {"x": [5.0, -5.0]}}}, "rotation_deg.x"),
    ({"colour": 1}, "part.p.colour: unknown key"),
])
def test_bad_study_is_a_clear_error(part, needle):
    with pytest.raises(ConfigError) as exc:
        load_study(_mini(**part))
    assert needle in str(exc.value)
    assert "\n" not in str(exc.value)


def test_requires_skips_a_part_with_unknown_keys_only():
    st = load_study(_mini(requires=["nosuch.nope"], dims={"nosuch.nope": [1, 2]}))
    assert st.parts[0].skipped and "nosuch.nope" in st.parts[0].skipped
    assert st.running_parts() == []
    with pytest.raises(ConfigError, match="unknown section 'nosuch'"):
        load_study(_mini(dims={"nosuch.nope": [1, 2]}))  # without `requires`: an error
    # in a skipped part, the keys this build has are still checked
    with pytest.raises(ConfigError, match='part.p.dims."gains.k_foo": unknown key'):
        load_study(_mini(requires=["nosuch.nope"], dims={"nosuch.nope": [1, 2],
                                                         "gains.k_foo": [1.0]}))
    with pytest.raises(ConfigError, match="gains.k_sigma: -1.0 is not allowed"):
        load_study(_mini(requires=["nosuch.nope"], dims={"gains.k_sigma": [-1.0]}))
    with pytest.raises(ConfigError, match="part.p.base.run.duration_s"):
        load_study(_mini(requires=["nosuch.nope"], base={"run": {"duration_s": -1.0}}))


def test_list_dimensions_set_a_component_or_scale():
    st = load_study(_mini(dims={"scene.init_rotation_deg[2]": [30.0],
                                "scene.init_translation_m*": [0.5]}))
    p = st.parts[0]
    cfg = p.config_at(p.points()[0])
    assert cfg["scene"]["init_rotation_deg"] == [10.0, 10.0, 30.0]
    assert cfg["scene"]["init_translation_m"] == pytest.approx([-0.05, -0.05, -0.075])


def test_cli_bad_study_exits_2(tmp_path, capsys):
    f = tmp_path / "bad.toml"
    f.write_text('[study]\nname = "bad"\n[[part]]\nname = "p"\nkind = "claims"\n'
                 'cases = ["case0"]\n[part.dims]\n"gains.k_foo" = [1.0]\n')
    assert main(["study", str(f), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("vsasfm: error: part.p.dims.") and "\n" not in err
    assert not (tmp_path / "o").exists() and not (tmp_path / "o.partial").exists()
    assert main(["study", "no_such_study"]) == 2
    assert "unknown study 'no_such_study'" in capsys.readouterr().err
    assert main(["study", "findings", "--reduced", "--workers", "0"]) == 2
    assert "--workers: 0 is not allowed" in capsys.readouterr().err


# ----------------------------------------------------------------------------- metrics
def _trace(P: np.ndarray, dt: float = 0.01) -> dict[str, np.ndarray]:
    n = len(P)
    t = np.arange(n) * dt
    tr = {"t": t, "px": P[:, 0], "py": P[:, 1], "pz": P[:, 2], "sigma2": np.full(n, 2.0),
          "nu": np.linspace(1.0, 0.5, n), "phase": np.ones(n)}
    tr["x0"], tr["y0"] = np.linspace(0, 1, n), np.zeros(n)
    return tr


def test_motion_metrics_straight_line_and_spiral():
    n = 101
    line = np.stack([np.linspace(0, 0.3, n), np.zeros(n), np.zeros(n)], axis=1)
    m = motion_metrics(_trace(line), 1)
    assert m["path_length_m"] == pytest.approx(0.3)
    assert m["peak_speed_mps"] == pytest.approx(0.3)  # 0.3 m in 1 s
    assert m["sigma2_integral"] == pytest.approx(2.0)
    assert m["phase1_straightness"] == pytest.approx(0.0)
    a = np.linspace(0, 3 * np.pi, 400)  # one and a half turns, shrinking, in a plane
    spiral = np.stack([np.cos(a) * (1 - a / 20), np.sin(a) * (1 - a / 20), 0 * a], axis=1)
    m = motion_metrics(_trace(spiral), 1)
    assert m["phase1_turn_deg"] == pytest.approx(540.0, rel=0.05)
    assert m["phase1_planarity"] == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("robot", ["gantry", "free"])
def test_fu_difference_is_zrate_times_z(tmp_path, robot):
    """The mechanism of the page: f_u(chi) - f_u(chi_hat) = zrate (chi - chi_hat), on the
    gantry and on the free camera (whose trace holds its position only)."""
    from vsasfm.sim.config import load
    from vsasfm.sim.simulator import simulate
    from vsasfm.study.runner import derived_columns

    cfg = load(None, ["run.case=case2", "run.duration_s=1.0", 'sensing.mode="ideal"',
                      f'robot.name="{robot}"'], profile="paper")
    tr = simulate(cfg).trace
    d = derived_columns({k: v[::50] for k, v in tr.items()}, cfg)
    for i in range(4):
        z = tr[f"chi{i}"][::50] - tr[f"chi_hat{i}"][::50]
        assert np.allclose(d[f"fu{i}"] - d[f"fu_hat{i}"], d[f"zrate{i}"] * z, atol=1e-12)
        assert np.all(d[f"obsrate{i}"] >= 0.0)
    assert np.max(np.abs(d["zrate0"])) > 0.0


# ----------------------------------------------------------------------------- end to end
@pytest.fixture(scope="module")
def reduced_out(tmp_path_factory):
    out = tmp_path_factory.mktemp("study") / "findings_reduced"
    res = run_study("findings", out, reduced=True, workers=1, log=lambda s: None)
    return out, res


@pytest.mark.slow
def test_reduced_study_end_to_end(reduced_out):
    out, res = reduced_out
    assert res["published"] == []  # a reduced study is never published
    meta = json.loads((out / "study.json").read_text())
    assert meta["generator"] == "vsasfm study" and meta["reduced"] is True
    rows = read_rows(out / "data" / "runs.csv")
    assert len(rows) == res["n_runs"] == meta["n_runs"] > 50
    assert {r["part"] for r in rows} == {p.name for p in load_study(
        FINDINGS, reduced=True).running_parts()}
    page = (out / "findings.md").read_text()
    assert page.startswith(PAGE_MARKER.format(name="findings"))
    assert "{{" not in page and "}}" not in page
    assert "Reduced study" in page
    for s in json.loads((out / "data" / "statements.json").read_text()):
        assert f"| {s['id']} |" in page
    for f in (out / "figures").glob("*.png"):
        assert f"figures/{f.name}" in page
    assert (out / "figures" / "decomposition_grid.png").is_file()
    assert list((out / "traces").glob("*.csv"))
    assert not out.with_name(out.name + ".partial").exists()
    assert [p.name for p in out.parent.iterdir() if "vsasfm-" in p.name] == []  # no stage


@pytest.mark.slow
def test_page_numbers_come_from_the_data(reduced_out, tmp_path):
    """Change one number in runs.csv: the regenerated page shows it, and its verdict."""
    out0, _ = reduced_out
    out = tmp_path / "copy"
    shutil.copytree(out0, out)
    path = out / "data" / "runs.csv"
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    head = rows[0]
    iz, ipart, icase = head.index("z_settle_s"), head.index("part"), head.index("case")
    for r in rows[1:]:
        if r[ipart] == "claims" and r[icase] == "case1":
            r[iz] = "3.14159"
    with open(path, "w", newline="") as fh:
        csv.writer(fh).writerows(rows)
    report_only(out)
    page = (out / "findings.md").read_text()
    s1 = next(line for line in page.splitlines() if line.startswith("| S1 |"))
    assert "= 3.14 s" in s1 and "**reproduced**" in s1
    for r in rows[1:]:
        if r[ipart] == "claims" and r[icase] == "case1":
            r[iz] = "7.5"
    with open(path, "w", newline="") as fh:
        csv.writer(fh).writerows(rows)
    report_only(out)
    s1 = next(line for line in (out / "findings.md").read_text().splitlines()
              if line.startswith("| S1 |"))
    assert "= 7.5 s" in s1 and "**not reproduced**" in s1
    values = json.loads((out / "data" / "values.json").read_text())
    assert values["claims.case1.z_settle_s"] == 7.5


def test_render_from_a_small_table():
    vals = {"a.x": 0.123456, "a.r": 0.5, "a.n": 7}
    page = render("x={{ a.x }} y={{ a.x | 2 }} r={{ a.r | pct }} n={{a.n}} "
                  "{{ table:a.t }} {{ figure:a_f | cap }} {{ skipped:b }}{{ b.z }}",
                  vals, {"a.t": "|T|"}, {"a_f": "figures/a_f.png"}, {"b": "needs k"}, "")
    assert page == ("x=0.123 y=0.12 r=50 % n=7 |T| ![cap](figures/a_f.png) "
                    "_Not run in this build: part `b` needs k._—")
    # a skipped part's note appears once, its tables after the note render empty
    page = render("{{ table:b.t }}|{{ table:b.u }}", vals, {}, {}, {"b": "needs k"}, "")
    assert page == "_Not run in this build: part `b` needs k._|"
    with pytest.raises(ConfigError, match="names no value"):
        render("{{ a.typo }}", vals, {}, {}, {}, "")
    with pytest.raises(ConfigError, match="names no figure"):
        render("{{ figure:a_g }}", vals, {}, {}, {}, "")


def test_strategies_analysis_on_synthetic_rows(tmp_path):
    """The strategies part's speed-up table and verdict, from rows made by hand (the part
    runs on any dimension: here gains.k_sigma stands for active.strategy)."""
    from vsasfm.study.analysis import Ctx, analyze_strategies

    st = load_study(_mini(kind="strategies", cases=["case1_no_active", "case1"],
                          dims={"gains.k_sigma": [0.5, 1.0]}))
    part = st.parts[0]
    rows = []
    for g, (z1, ok1) in enumerate(((2.0, True), (1.0, True))):
        rows.append({"part": "p", "start": "base", "point": g, "pose_index": 0,
                     "case": "case1", "z_settle_s": z1, "success": ok1,
                     "end_reason": "completed", "run_id": f"b{g}1"})
        rows.append({"part": "p", "start": "base", "point": g, "pose_index": 0,
                     "case": "case1_no_active", "z_settle_s": 3.0, "success": True,
                     "end_reason": "completed", "run_id": f"b{g}n"})
        for i in range(4):
            rows.append({"part": "p", "start": "starts", "point": g, "pose_index": i,
                         "case": "case1", "z_settle_s": z1, "end_reason": "completed",
                         "success": g == 0 or i < 2, "run_id": f"s{g}{i}1"})
            rows.append({"part": "p", "start": "starts", "point": g, "pose_index": i,
                         "case": "case1_no_active", "z_settle_s": 3.0,
                         "end_reason": "completed", "success": True, "run_id": f"s{g}{i}n"})
    vals, tables = analyze_strategies(Ctx(part, rows, {}, tmp_path))
    assert vals["p.g0.speedup"] == pytest.approx(1.5)
    assert vals["p.g1.speedup"] == pytest.approx(3.0)
    assert vals["p.g1.speedup_starts_median"] == pytest.approx(3.0)
    # point 1 is faster but loses success on the starts (50 % vs 100 %): point 0 is best
    assert vals["p.best.speedup"] == pytest.approx(1.5)
    assert vals["p.best.point"] == "gains.k_sigma = 0.5"
    assert vals["p.meets_1p5x"] is True
    assert "| 1 | 3 | completed | 3 | 50 % | 100 % |" in tables["p.speedup"]


def test_statements_follow_the_numbers():
    base = {"claims.case1.z_settle_s": 2.0, "claims.case2.z_settle_s": 5.0,
            "claims.case1.z_final": 0.01, "claims.case2.z_final": 0.5}
    s = {x["id"]: x for x in statements(base, {"claims": "claims"})}
    assert s["S1"]["verdict"] == "reproduced" and s["S2"]["verdict"] == "reproduced"
    assert s["S10"]["verdict"].startswith("not tested")
    s = {x["id"]: x for x in statements({**base, "claims.case2.z_settle_s": 3.0},
                                        {"claims": "claims"})}
    assert s["S2"]["verdict"] == "not reproduced"
    assert fmt(3.0) in s["S2"]["measured"]


# ----------------------------------------------------------------------------- folders
def test_never_overwrites_a_folder_it_did_not_write(tmp_path):
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("keep")
    with pytest.raises(ConfigError, match="not empty and not a vsasfm output"):
        check_out(foreign)
    assert main(["study", "findings", "--reduced", "--out", str(foreign)]) == 2
    assert (foreign / "notes.txt").read_text() == "keep"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mine"]


@pytest.mark.slow
def test_publish_writes_the_page_and_figures_and_respects_foreign_files(reduced_out,
                                                                         tmp_path):
    out0, _ = reduced_out
    out = tmp_path / "o"
    shutil.copytree(out0, out)
    origin = tmp_path / "proj" / "configs" / "studies" / "findings.toml"
    spec = json.loads((out / "study.json").read_text())["spec"]
    st = load_study(spec, origin=origin)
    assert st.page == tmp_path / "proj" / "docs" / "findings.md"
    written = publish(st, out)
    assert st.page in written
    page = st.page.read_text()
    links = [line.split("](")[1].split(")")[0] for line in page.splitlines() if "![" in line]
    assert links and all((st.page.parent / link).is_file() for link in links)
    (st.figures / "my_sketch.png").write_text("a user's figure")
    publish(st, out)  # ours: replaced (a user's file among the figures kept)
    assert (st.figures / "my_sketch.png").read_text() == "a user's figure"
    (st.page.parent / f".{st.page.name}.vsasfm.json").unlink()  # as checked out of git:
    publish(st, out)  # the page is recognized by its first line
    assert not [p.name for p in st.page.parent.rglob("*") if "vsasfm-tmp" in p.name
                or "vsasfm-lock" in p.name]
    st.page.write_text("# my own page\n")
    with pytest.raises(ConfigError, match="study.page"):
        publish(st, out)
    assert st.page.read_text() == "# my own page\n"


def test_ctrl_c_while_publishing_is_one_line_and_exit_130(tmp_path, monkeypatch):
    import vsasfm.study.driver as drv

    st = load_study(find_study("findings"))

    def interrupted(*a, **k):
        raise KeyboardInterrupt
    monkeypatch.setattr(drv, "publish", interrupted)
    said = []
    assert drv._publish(st, tmp_path / "o", said.append) == ([], True)
    assert len(said) == 1 and said[0].startswith("vsasfm: interrupted while publishing; the "
                                                 f"study is complete in {tmp_path / 'o'}")
