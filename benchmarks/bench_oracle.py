"""`vsasfm bench` with the NumPy oracle as the baseline of the loop ticks.

The oracle (``tests/oracle.py``: the straightforward NumPy implementation of the loop, kept
as the tests' reference) is part of the repository, not of the package: production code
never imports the tests, so ``vsasfm bench`` alone times the stepped engine as its
baseline. From a checkout this script passes the oracle in, and the table gains
``baseline_loop_tick_us`` (the oracle loop on the stepped schedule), ``speedup``,
``baseline_servo_loop_tick_us`` and ``servo_loop_speedup``.

    python3 benchmarks/bench_oracle.py [--json] [--repeat N]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import oracle  # noqa: E402  (tests/oracle.py)
from vsasfm.bench import run_bench  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="one JSON object instead of the table")
    ap.add_argument("--repeat", type=int, default=5, help="repetitions per timing (medians)")
    a = ap.parse_args()
    run_bench(json_out=a.json, repeat=a.repeat, oracle=oracle)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
