"""Sweeps on Dask: plan determinism, execution on a LocalCluster, resume, replay, errors.

Runs are 1 s long with ideal sensing (the metrics are not the point here, the bookkeeping
is); two clusters are started (2 worker processes, then 1) and one in-process cluster.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

pytest.importorskip("distributed")

from vsasfm.campaign import load_sweep, plan, replay, run_sweep  # noqa: E402
from vsasfm.campaign import worker as worker_mod  # noqa: E402
from vsasfm.campaign.plan import pose_infeasibility  # noqa: E402
from vsasfm.experiments.metrics import match_time  # noqa: E402
from vsasfm.sim.config import ConfigError  # noqa: E402

METRICS = ["nu0", "nu_final", "z_final", "z0_norm", "sigma2_max", "nu_match_s", "t_end_s"]


def small_spec(n_runs: int = 2) -> dict:
    return {
        "sweep": {"name": "t", "n_runs": n_runs, "seed": 11, "cases": ["case1", "case0"],
                  "batch_size": 2, "retries": 0},
        "base": {"run": {"duration_s": 1.0}, "sensing": {"mode": "ideal"}},
        "domain": {"translation_m": {"x": [-0.02, 0.02], "y": [-0.02, 0.02]},
                   "rotation_deg": {"z": [-5.0, 5.0]}},
    }


@pytest.fixture(scope="module")
def small_sweep(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep") / "out"
    df = run_sweep(small_spec(), out, workers=2, progress=False)
    return out, df


# ----------------------------------------------------------------------------- plan
def test_plan_is_deterministic_and_shares_pose_and_seed_across_cases():
    sw = load_sweep(small_spec(3))
    a, b = plan(sw), plan(load_sweep(small_spec(3)))
    assert [r["config"] for r in a.runs()] == [r["config"] for r in b.runs()]
    for g in a.groups:
        cfgs = [r["config"] for r in g["runs"]]
        assert [r["case"] for r in g["runs"]] == ["case0", "case1"]  # reference first
        assert len({json.dumps(c["scene"]) for c in cfgs}) == 1
        assert len({c["run"]["seed"] for c in cfgs}) == 1
    # seeds: children of SeedSequence(seed).spawn(n); growing n_runs keeps the first draws
    kids = np.random.SeedSequence(11).spawn(3)
    for i, g in enumerate(a.groups):
        run_ss = kids[i].spawn(2)[1]
        assert g["runs"][0]["seed"] == int(run_ss.generate_state(1, dtype=np.uint32)[0])
    a2 = plan(load_sweep(small_spec(2)))
    assert [r["config"] for r in a2.runs()] == [r["config"] for r in a.runs()[:4]]
    # the draws are inside the documented domain around the base pose
    base_t = np.array(sw.base_config["scene"]["init_translation_m"])
    base_r = np.array(sw.base_config["scene"]["init_rotation_deg"])
    for r in a.runs():
        dt = np.array(r["init_translation_m"]) - base_t
        dr = np.array(r["init_rotation_deg"]) - base_r
        assert np.all(np.abs(dt[:2]) <= 0.02) and dt[2] == 0.0
        assert dr[0] == dr[1] == 0.0 and abs(dr[2]) <= 5.0


def test_infeasible_draws_are_redrawn_and_counted():
    spec = small_spec(20)
    spec["domain"] = {"rotation_deg": {"z": [-60.0, 60.0]}, "translation_m": {"x": [-0.1, 0.1]}}
    p = plan(load_sweep(spec))
    assert sum(p.redraws.values()) > 0
    assert set(p.redraws) <= {"unreachable", "behind_camera", "out_of_image"}
    assert sum(g["runs"][0]["n_redraws"] for g in p.groups) == sum(p.redraws.values())
    for g in p.groups:
        assert pose_infeasibility(g["runs"][0]["config"]) is None
    spec["domain"] = {"translation_m": {"z": [0.45, 0.46]}}  # 4-5 cm from the target
    spec["sweep"]["max_redraws"] = 5
    with pytest.raises(ConfigError, match="domain: no feasible initial pose"):
        plan(load_sweep(spec))


def test_grid_cartesian_product():
    spec = small_spec(1)
    spec["grid"] = {"gains.k_sigma": [0.5, 1.0], "observer": {"alpha": [500, 1500, 3000]}}
    sw = load_sweep(spec)
    assert sw.grid_keys == ["gains.k_sigma", "observer.alpha"]
    pts = sw.grid_points()
    assert len(pts) == 6 and pts[1] == {"gains.k_sigma": 0.5, "observer.alpha": 1500.0}
    p = plan(sw)
    assert sw.n_total == 12 == len(p.runs())
    r = p.groups[5]["runs"][1]
    assert r["config"]["gains"]["k_sigma"] == 1.0 and r["config"]["observer"]["alpha"] == 3000.0
    assert r["run_id"] == "p00000_g005_case1"


# ----------------------------------------------------------------------------- errors
BAD = [
    (lambda s: s["sweep"].update(n_rns=3), "sweep.n_rns: unknown key"),
    (lambda s: s["sweep"].update(n_runs="3"), "sweep.n_runs: expected an integer"),
    (lambda s: s["sweep"].update(n_runs=0), "sweep.n_runs"),
    (lambda s: s["sweep"].update(cases=["case1", "case9"]), "sweep.cases"),
    (lambda s: s["sweep"].pop("name"), "sweep.name: missing"),
    (lambda s: s.update(extra={}), "extra: unknown table"),
    (lambda s: s["base"].update(gains={"k_q": 1.0}), "base.gains.k_q: unknown key"),
    (lambda s: s["base"].update(run={"case": "case0"}), "base.run.case: not allowed"),
    (lambda s: s["base"].update(sensing={"noise_px": -1.0}), "base.sensing.noise_px"),
    (lambda s: s["domain"].update(translation_m={"x": [0.02, -0.02]}),
     "domain.translation_m.x: lo > hi"),
    (lambda s: s["domain"].update(rotation_deg={"w": [0, 1]}), "domain.rotation_deg.w"),
    (lambda s: s["domain"].update(rotation_deg={"z": [-120.0, 0.0]}),
     "domain.rotation_deg.z: .* out of range"),
    (lambda s: s["domain"].update(translation_m={"y": [0.1]}), "domain.translation_m.y"),
    (lambda s: s.update(grid={"gains.k_sgma": [1.0]}), "grid.gains.k_sgma: unknown key"),
    (lambda s: s.update(grid={"gains.k_sigma": [1.0, -1.0]}), "grid.gains.k_sigma"),
    (lambda s: s.update(grid={"gains.k_sigma": []}), "grid.gains.k_sigma: expected a non-empty"),
    (lambda s: s.update(grid={"scene.init_rotation_deg": [[0, 0, 0]]}),
     "grid.scene.init_rotation_deg: cannot be gridded"),
]


@pytest.mark.parametrize("mutate,msg", BAD)
def test_bad_sweep_raises_naming_the_key_and_writes_nothing(tmp_path, mutate, msg):
    spec = small_spec()
    mutate(spec)
    out = tmp_path / "out"
    with pytest.raises(ConfigError, match=msg):
        run_sweep(spec, out, workers=1, progress=False)
    assert not out.exists()


def test_cli_bad_sweep_file_exit_code_2(tmp_path, capsys):
    from vsasfm.cli import main

    f = tmp_path / "bad.toml"
    f.write_text('[sweep]\nname = "x"\nn_runs = 2\ncases = ["case1"]\nbatch = 4\n')
    out = tmp_path / "out"
    assert main(["sweep", str(f), "--out", str(out)]) == 2
    assert "sweep.batch: unknown key" in capsys.readouterr().err
    assert not out.exists()


# ----------------------------------------------------------------------------- execution
@pytest.mark.slow
def test_small_sweep_on_local_cluster(small_sweep):
    out, df = small_sweep
    assert list(df["run_id"]) == ["p00000_g000_case1", "p00000_g000_case0",
                                  "p00001_g000_case1", "p00001_g000_case0"]
    assert sorted(p.name for p in (out / "runs").glob("*")) == sorted(
        f"{r}.json" for r in df["run_id"])
    back = pd.read_parquet(out / "results.parquet")
    pd.testing.assert_frame_equal(back, df)
    assert (df["end_reason"] == "completed").all()
    assert not df["success"].any()  # 1 s is far too short to converge
    assert set(df["fail_reason"]) == {"not_converged"}
    for _, g in df.groupby("pose_index"):
        assert g["seed"].nunique() == 1 and g["init_rz_deg"].nunique() == 1
    c1, c0 = df[df.case == "case1"], df[df.case == "case0"]
    assert "nu_match_s" in c1 and c0["nu_match_s"].isna().all()
    for m in ("z_settle_s", "nu_final", "sigma2_max", "t_phase3_s", "end_detail", "wall_s"):
        assert m in df
    rec = json.loads((out / "runs" / "p00000_g000_case1.json").read_text())
    assert rec["config"]["run"]["case"] == "case1" and rec["config"]["run"]["duration_s"] == 1.0
    man = json.loads((out / "manifest.json").read_text())
    assert man["sessions"][-1]["executed"] == 4 and man["sessions"][-1]["status"] == "finished"
    rep = (out / "report.md").read_text()
    assert "## Success rate per case" in rep and "## Failures (4)" in rep
    assert "p00001_g000_case0" in rep and str(int(c0["seed"].iloc[1])) in rep
    for f in ("z_settle_s.png", "nu_match_s.png", "success_rate.png"):
        assert (out / "figures" / f).stat().st_size > 1000


@pytest.mark.slow
def test_replay_reproduces_the_run(small_sweep, tmp_path):
    out, df = small_sweep
    row = df.iloc[2]
    res = replay(out, row["run_id"], tmp_path / "replay")
    assert res.extras["matches_sweep"]
    m = res.extras["metrics"]
    assert m["nu_final"] == row["nu_final"] and m["z_final"] == row["z_final"]
    assert res.config["run"]["seed"] == row["seed"]
    assert (tmp_path / "replay" / "trace.csv").is_file()
    with pytest.raises(ConfigError, match="run_id"):
        replay(out, "p09999_g000_case1")
    # nu_match_s of case1 is measured against case0 of the same pose
    ref = replay(out, df.iloc[3]["run_id"])
    assert ref.config["run"]["case"] == "case0" and ref.config["scene"] == res.config["scene"]
    tm = match_time(res.trace["t"], res.trace["nu"], ref.trace["t"], ref.trace["nu"],
                    0.02 * res.summary["nu0"])
    assert (tm is None and np.isnan(row["nu_match_s"])) or tm == row["nu_match_s"]


@pytest.mark.slow
def test_resume_runs_only_the_missing_runs(small_sweep, tmp_path):
    src, df0 = small_sweep
    out = tmp_path / "out"
    shutil.copytree(src, out)
    with pytest.raises(ConfigError, match="already holds a vsasfm sweep"):
        run_sweep(small_spec(), out, workers=1, progress=False)
    # an interrupted sweep: two runs lost; and one more pose draw requested
    (out / "runs" / "p00000_g000_case0.json").unlink()
    (out / "runs" / "p00001_g000_case1.json").unlink()
    kept = {p.name: p.stat().st_mtime_ns for p in (out / "runs").glob("*.json")}
    df = run_sweep(small_spec(3), out, workers=1, resume=True, progress=False)
    man = json.loads((out / "manifest.json").read_text())
    assert man["sessions"][-1]["executed"] == 4  # 2 lost + 2 of the new pose
    assert man["sessions"][-1]["already_done"] == 2
    assert {p.name: p.stat().st_mtime_ns for p in (out / "runs").glob("*.json")
            if p.name in kept} == kept
    assert len(df) == 6
    # determinism: the re-run runs (other processes) give the same numbers
    a = df[df.pose_index < 2].reset_index(drop=True)
    pd.testing.assert_frame_equal(a[["run_id", "seed"] + METRICS],
                                  df0[["run_id", "seed"] + METRICS])
    # resuming after the code defaults changed is refused (runs would mix two configs)
    man["base_config"]["scene"]["home_q"][2] = 0.1
    (out / "manifest.json").write_text(json.dumps(man))
    with pytest.raises(ConfigError, match=r"scene\.home_q: the defaults changed"):
        run_sweep(small_spec(3), out, workers=1, resume=True, progress=False)
    # a different sweep in the same directory is refused
    other = small_spec(3)
    other["base"]["run"]["duration_s"] = 2.0
    with pytest.raises(ConfigError, match="base.run"):
        run_sweep(other, out, workers=1, resume=True, progress=False)


def test_failing_task_is_recorded_as_task_error(tmp_path, monkeypatch):
    from distributed import LocalCluster

    def boom(spec, ratio):
        raise RuntimeError(f"boom in {spec['run_id']}")

    monkeypatch.setattr(worker_mod, "run_one", boom)
    spec = small_spec(2)
    spec["sweep"]["retries"] = 1
    out = tmp_path / "out"
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                      dashboard_address=":0") as cluster:
        df = run_sweep(spec, out, scheduler=cluster.scheduler_address, progress=False)
        assert len(df) == 4 and (df["end_reason"] == "task_error").all()
        assert df["error"].str.contains("RuntimeError: boom in").all()
        assert not df["success"].any()
        man = json.loads((out / "manifest.json").read_text())
        assert man["sessions"][-1]["task_errors"] == 2
        assert "task_error" in (out / "report.md").read_text()
        # task_error runs are run again on resume
        monkeypatch.undo()
        df = run_sweep(spec, out, scheduler=cluster.scheduler_address, resume=True,
                       progress=False)
    assert (df["end_reason"] == "completed").all() and (df["error"] == "").all()
    man = json.loads((out / "manifest.json").read_text())
    assert man["sessions"][-1]["executed"] == 4 and man["sessions"][-1]["task_errors"] == 0


def test_run_batch_measures_nu_match_against_case0_of_the_group(monkeypatch):
    t = np.linspace(0.0, 2.0, 201)
    nu_ref = np.exp(-t)
    late = nu_ref + 0.5 * np.exp(-5.0 * t) * (t > 0)  # departs, then rejoins the reference

    def fake(spec, ratio):
        nu = nu_ref if spec["case"] == "case0" else late
        row = worker_mod._identity(spec)
        row.update({"nu0": 1.0, "nu_match_s": None, "end_reason": spec["_end"]})
        return row, t, nu

    monkeypatch.setattr(worker_mod, "run_one", fake)
    groups = plan(load_sweep(small_spec(1))).groups
    for r in groups[0]["runs"]:
        r["_end"] = "completed"
    rows = worker_mod.run_batch(groups, 0.01)
    assert [r["case"] for r in rows] == ["case0", "case1"]
    expect = match_time(t, late, t, nu_ref, 0.02)
    assert rows[0]["nu_match_s"] is None and rows[1]["nu_match_s"] == expect > 0.5
    # no match when the reference (or the run) was stopped by a fault
    for bad in (0, 1):
        groups[0]["runs"][bad]["_end"] = "joint_limit"
        assert worker_mod.run_batch(groups, 0.01)[1]["nu_match_s"] is None
        groups[0]["runs"][bad]["_end"] = "completed"
    # a case0 re-run only as the reference (resume) gives no row
    groups[0]["runs"][0]["reference_only"] = True
    rows = worker_mod.run_batch(groups, 0.01)
    assert [r["case"] for r in rows] == ["case1"] and rows[0]["nu_match_s"] == expect


# ---------------------------------------------------------------- bad input and output folders
@pytest.mark.slow
def test_resume_with_a_damaged_store_is_one_clear_error(small_sweep, tmp_path):
    src, _ = small_sweep
    for damage, msg in [
        (lambda o: (o / "runs" / "p00000_g000_case0.json").write_text("{torn"),
         "run record: .*p00000_g000_case0.json is damaged"),
        (lambda o: (o / "runs" / "p00000_g000_case1.json").write_text('{"run_id": "x"}'),
         "not the record of run p00000_g000_case1"),
        (lambda o: (o / "sweep.json").write_text("[1"), "sweep.json: .* is damaged"),
        (lambda o: (o / "manifest.json").write_bytes(b"\xff"), "manifest.json: .* is damaged"),
        (lambda o: (o / "sweep.json").unlink(), "sweep.json: missing"),
    ]:
        out = tmp_path / "out"
        shutil.rmtree(out, ignore_errors=True)
        shutil.copytree(src, out)
        damage(out)
        before = {p.name: p.read_bytes() for p in out.rglob("*") if p.is_file()}
        with pytest.raises(ConfigError, match=msg):
            run_sweep(small_spec(), out, workers=1, resume=True, progress=False)
        assert {p.name: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before


@pytest.mark.slow
def test_resume_smaller_n_runs_drops_rows_keeps_records_ignores_strays(small_sweep, tmp_path):
    src, df0 = small_sweep
    out = tmp_path / "out"
    shutil.copytree(src, out)
    (out / "runs" / "notes.txt").write_text("a user's file")
    (out / "runs" / "other.json").write_text("not ours")
    (out / "runs" / ".p00000_g000_case0.json.123.tmp").write_text("{torn")  # a cut write
    df = run_sweep(small_spec(1), out, workers=1, resume=True, progress=False)
    assert len(df) == 2 and set(df["pose_index"]) == {0}  # the old rows of pose 1: dropped
    assert (out / "runs" / "p00001_g000_case1.json").is_file()  # ...but kept on disk
    assert (out / "runs" / "notes.txt").read_text() == "a user's file"
    assert not list((out / "runs").glob(".*.tmp"))
    df = run_sweep(small_spec(2), out, workers=1, resume=True, progress=False)
    assert len(df) == len(df0)  # growing back: nothing was lost, nothing re-run
    assert json.loads((out / "manifest.json").read_text())["sessions"][-1]["executed"] == 0


def test_sweep_options_checked_before_anything(tmp_path, monkeypatch):
    from vsasfm.campaign import driver

    out = tmp_path / "out"
    for kw, msg in [({"workers": -1}, "--workers: -1 is not allowed"),
                    ({"workers": 10**6}, "--workers"),
                    ({"scheduler": "tcp://nohost"}, "--scheduler: 'tcp://nohost' is not"),
                    ({"scheduler": "tcp://h:99999"}, "--scheduler"),
                    ({"scheduler": "http://h:1"}, "--scheduler")]:
        with pytest.raises(ConfigError, match=msg):
            run_sweep(small_spec(), out, progress=False, **kw)
        assert not out.exists()
    monkeypatch.setattr(driver, "CONNECT_TIMEOUT_S", 2.0)
    with pytest.raises(ConfigError, match="no scheduler answered at tcp://127.0.0.1:1 "
                                          "within 2 s"):
        run_sweep(small_spec(), out, scheduler="tcp://127.0.0.1:1", progress=False)
    assert list(tmp_path.iterdir()) == []  # and a retry is not blocked


def test_scheduler_without_workers_is_a_message_in_bounded_time(tmp_path, monkeypatch):
    from distributed import LocalCluster

    from vsasfm.campaign import driver

    monkeypatch.setattr(driver, "WORKER_TIMEOUT_S", 1.0)
    out = tmp_path / "out"
    with LocalCluster(n_workers=0, processes=False, dashboard_address=":0") as cluster:
        with pytest.raises(ConfigError, match="has no worker"):
            run_sweep(small_spec(), out, scheduler=cluster.scheduler_address, progress=False)
    assert not out.exists()


def test_interrupt_loses_nothing_and_resume_completes(tmp_path, monkeypatch):
    from distributed import LocalCluster

    from vsasfm.campaign import driver

    real = driver.write_run
    calls = []

    def write_then_interrupt(runs_dir, row, config):
        real(runs_dir, row, config)
        calls.append(row["run_id"])
        if len(calls) == 2:  # after the first task (one group, two runs)
            raise KeyboardInterrupt

    monkeypatch.setattr(driver, "write_run", write_then_interrupt)
    out = tmp_path / "out"
    spec = small_spec(3)
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                      dashboard_address=":0") as cluster:
        with pytest.raises(KeyboardInterrupt):
            run_sweep(spec, out, scheduler=cluster.scheduler_address, progress=False)
        kept = sorted(p.name for p in (out / "runs").glob("*.json"))
        assert kept == sorted(f"{c}.json" for c in calls)
        man = json.loads((out / "manifest.json").read_text())
        assert man["sessions"][-1]["status"] == "interrupted"
        monkeypatch.undo()
        df = run_sweep(spec, out, scheduler=cluster.scheduler_address, resume=True,
                       progress=False)
    assert len(df) == 6
    assert json.loads((out / "manifest.json").read_text())["sessions"][-1]["executed"] == 4


def test_worker_processes_start_with_sigint_ignored():
    import signal

    from vsasfm.campaign.driver import _sigint_ignored

    before = signal.getsignal(signal.SIGINT)
    with _sigint_ignored():
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    assert signal.getsignal(signal.SIGINT) is before


def test_force_replaces_a_sweep_and_a_failed_start_leaves_no_folder(small_sweep, tmp_path,
                                                                     monkeypatch):
    from vsasfm.campaign import driver

    src, _ = small_sweep
    out = tmp_path / "out"
    shutil.copytree(src, out)
    (out / "mine.txt").write_text("user")

    def no_cluster(workers, scheduler):
        raise ConfigError("--scheduler: unreachable (test)")

    monkeypatch.setattr(driver, "_make_client", no_cluster)
    with pytest.raises(ConfigError, match="unreachable"):
        run_sweep(small_spec(), out, workers=1, progress=False, force=True)
    assert (out / "runs").is_dir() and (out / "mine.txt").is_file()  # nothing removed yet
    fresh = tmp_path / "fresh"
    with pytest.raises(ConfigError, match="unreachable"):
        run_sweep(small_spec(), fresh, workers=1, progress=False)
    assert not fresh.exists()


@pytest.mark.parametrize("path", sorted(
    (Path(__file__).resolve().parents[1] / "configs" / "sweeps").glob("*.toml")),
    ids=lambda p: p.stem)
def test_shipped_sweeps_validate_and_plan(path) -> None:
    """Every shipped sweep file loads (its keys against the schema) and plans its first
    poses (reachable, points in the image), every grid point and case for each."""
    import dataclasses

    spec = load_sweep(path)
    assert spec.n_runs >= 8
    small = dataclasses.replace(spec, n_runs=3)
    runs = plan(small).runs()
    assert len(runs) == 3 * len(small.grid_points()) * len(small.cases)
