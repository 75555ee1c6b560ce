"""The first ``vsasfm run`` of a fresh clone whose kernels are already compiled; prints JSON.

    python3 benchmarks/bench_first_run.py [--ref REF] [--baseline REF] [--runs 5]
                                          [--kernel-cache DIR] [--pdf]

What ``/work/shared/tools/cold_start.sh`` calls the second clone: ``git clone`` of ``REF``
(default: the checked-out commit) into a temporary folder, the default scenario with ideal
sensing (a configuration file ``[sensing] mode = "ideal"``), ``python3 -m vsasfm.cli run``
timed from outside (the interpreter's start and end included), with a fresh ``HOME`` that a
first clone's run has warmed (matplotlib's font cache; ``cold_start.sh`` shares it between
its two clones). Each timed run is the first of its own fresh clone: nothing of an earlier
run (``__pycache__``, a figure) is reused. The kernels come from ``--kernel-cache`` (a
``VSASFM_NUMBA_BASE``; default: the user's cache, where the first clone's run compiles them
if they are missing: minutes). ``--baseline REF`` times that commit too, alternating with
``REF`` in the same session: the ratio of the medians is what the change bought. The load
average before each run is recorded (the machine may be shared).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _load() -> float:
    try:
        return float(Path("/proc/loadavg").read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return float("nan")


def _commit(ref: str) -> str:
    return subprocess.run(["git", "-C", str(ROOT), "rev-parse", ref], check=True,
                          capture_output=True, text=True).stdout.strip()


def _clone(commit: str, dst: Path) -> None:
    subprocess.run(["git", "clone", "-q", "--no-checkout", str(ROOT), str(dst)], check=True)
    subprocess.run(["git", "-C", str(dst), "checkout", "-q", commit], check=True)


def _run(clone: Path, work: Path, out: Path, env: dict[str, str], extra: list[str]) -> float:
    env = {**env, "PYTHONPATH": str(clone / "src")}
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "vsasfm.cli", "run", str(work / "c.toml"),
                        "--out", str(out), *extra], cwd=clone, env=env, capture_output=True,
                       text=True)
    dt = time.perf_counter() - t0
    if r.returncode != 0:
        raise SystemExit(f"bench_first_run: the run in {clone} failed: "
                         f"{(r.stderr.strip().splitlines() or ['?'])[-1]}")
    if "compiling" in r.stderr:
        raise SystemExit("bench_first_run: the run compiled kernels (a cold cache: give "
                         "--kernel-cache a warm one, or run again)")
    return dt


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ref", default="HEAD", help="the commit to time (default HEAD)")
    ap.add_argument("--baseline", default=None, help="a commit timed alternately with --ref")
    ap.add_argument("--runs", type=int, default=5, help="timed fresh clones per commit")
    ap.add_argument("--kernel-cache", default=None, help="VSASFM_NUMBA_BASE of warm kernels")
    ap.add_argument("--pdf", action="store_true", help="time `vsasfm run --pdf`")
    a = ap.parse_args(argv)
    refs = {"ref": _commit(a.ref)}
    if a.baseline:
        refs["baseline"] = _commit(a.baseline)
    extra = ["--pdf"] if a.pdf else []
    with tempfile.TemporaryDirectory(prefix="vsasfm-first-run-") as tmp:
        work = Path(tmp)
        (work / "c.toml").write_text('[sensing]\nmode = "ideal"\n')
        env = {**os.environ, "HOME": str(work / "home"),
               "XDG_CACHE_HOME": str(work / "home" / ".cache")}
        if a.kernel_cache:
            env["VSASFM_NUMBA_BASE"] = str(Path(a.kernel_cache).resolve())
        else:  # the user's cache, not the fresh HOME's (that would compile every time)
            env["VSASFM_NUMBA_BASE"] = str(Path("~/.cache/vsasfm/numba").expanduser())
        _clone(refs["ref"], work / "first")  # warms HOME (and the kernels, if cold)
        _run(work / "first", work, work / "o-first", env, extra)
        times: dict[str, list[float]] = {k: [] for k in refs}
        loads: list[float] = []
        for i in range(a.runs):
            for key, commit in refs.items():
                clone = work / f"{key}-{i}"
                _clone(commit, clone)
                loads.append(_load())
                times[key].append(_run(clone, work, work / f"o-{key}-{i}", env, extra))
    res: dict[str, object] = {"what": "first `vsasfm run` of a fresh clone, warm kernels, s",
                              "pdf": a.pdf, "cpus": os.cpu_count(), "load_avg": loads}
    for key, ts in times.items():
        res[key] = {"commit": refs[key][:12], "median_s": round(statistics.median(ts), 3),
                    "runs_s": [round(t, 3) for t in ts]}
    if "baseline" in times:
        res["ratio_median"] = round(statistics.median(times["ref"])
                                    / statistics.median(times["baseline"]), 3)
    print(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
