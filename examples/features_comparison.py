"""The comparison table and the sigma^2 figure of ``docs/features.md`` from `vsasfm paper`
outputs: the square's points (planar), the same points under the spherical projection, the
sphere and the cylinder, on the same start.

Usage: ``python examples/features_comparison.py OUT_FIG LABEL=PAPER_DIR ...``; prints the
Markdown table (estimation time ``z_settle_s``, servo time ``nu_settle_1pct_s``, mean
``sigma^2`` over 0-5 s, final relative error of ``chi_hat``) and writes the figure of
``sigma^2(t)`` in case 1 and with ``k_sigma = 0``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from vsasfm.experiments.io import load_run

RUNS = ("case1", "case1_no_active", "case2", "case0")


def _fmt(x):
    return "—" if x is None else (f"{x:.3g}" if isinstance(x, float) else str(x))


def main(out_fig: str, dirs: dict[str, Path]) -> str:
    rows = ["| target | run | end | estimation: z_settle_s | servo: nu_settle_1pct_s | "
            "mean sigma^2 0-5 s | chi_hat error at the end |", "|---|---|---|---|---|---|---|"]
    fig = Figure(figsize=(9, 3.4))
    axs = fig.subplots(1, 2)
    for label, d in dirs.items():
        for run in RUNS:
            tr, summ, _ = load_run(d / run)
            chi = [k for k in tr if k.startswith("chi_hat")]
            err = max(abs(tr[c][-1] - tr[c.replace("_hat", "")][-1])
                      / tr[c.replace("_hat", "")][-1] for c in chi)
            rows.append(f"| {label} | {run} | {summ['end_reason']} | {_fmt(summ.get('z_settle_s'))}"
                        f" | {_fmt(summ.get('nu_settle_1pct_s'))} | "
                        f"{_fmt(summ.get('sigma2_mean_0_5s'))} | {err:.2g} |")
            if run in ("case1", "case1_no_active"):
                ax = axs[0 if run == "case1" else 1]
                ax.semilogy(tr["t"], np.maximum(tr["sigma2"], 1e-9), label=label)
    for ax, title in zip(axs, ("case 1", "case 1, k_sigma = 0"), strict=True):
        ax.set_title(f"sigma^2 ({title})")
        ax.set_xlabel("t [s]")
        ax.set_xlim(0, 15)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out_fig, dpi=110)
    return "\n".join(rows)


if __name__ == "__main__":
    print(main(sys.argv[1], {a.split("=", 1)[0]: Path(a.split("=", 1)[1]) for a in sys.argv[2:]}))
