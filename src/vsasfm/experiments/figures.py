"""Figures of [P] Sec. IV from saved results (never re-simulates).

Each function takes traces (dicts of columns, as read from ``trace.csv``) and writes one file
per format of ``formats`` (:data:`FORMATS`: PNG and PDF). :func:`paper_figures` draws Fig. 1-5
from a ``vsasfm paper`` output directory, in both formats; :func:`run_figures` draws what one
run's data support (a ``vsasfm run`` folder or a
:class:`~vsasfm.experiments.logger.RunLogger` folder from a real robot), PNG unless asked for
PDF too (:data:`RUN_FORMATS`; a PDF costs as much to save as a PNG: 0.3 s a figure).

The figures are :class:`matplotlib.figure.Figure` objects saved directly, without pyplot:
importing this module never selects or switches matplotlib's backend (a notebook user's
backend stays theirs). matplotlib is imported when a figure is drawn, not with this module
(0.7 s: a process that only plans the figures, or has them drawn by
:mod:`~vsasfm.experiments.figure_pool`, never pays it).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..control.gains import Gains
from ..features.points import FloatArray

if TYPE_CHECKING:
    from matplotlib.figure import Figure

PHASE_COLORS = {1: "tab:blue", 2: "tab:red", 3: "tab:green"}
CASE_STYLE = {
    "case0": dict(color="black", ls="--", label="case 0: (9), true $\\chi$"),
    "case1": dict(color="tab:blue", ls="-", label="case 1: three phases + observer"),
    "case2": dict(color="tab:red", ls="-", label="case 2: (9) + observer"),
    "case3": dict(color="tab:green", ls="-", label="case 3: (9), $\\hat\\chi=\\chi^*$"),
    "case1_no_phase2": dict(color="m", ls="-", label="phase 1 $\\to$ 3 (no phase 2)"),
    "case1_no_active": dict(color="tab:orange", ls="-.", label="case 1, $k_\\sigma=0$"),
}
#: Cases whose controller does not use the observer's estimate (case 0: the true chi, case
#: 3: chi*); the observer still runs beside the loop, so their ``z_norm`` is the error of an
#: estimate nobody uses.
PASSIVE_OBSERVER = ("case0", "case3")


def _style(name: str) -> dict[str, Any]:
    """The line style of a run: the paper's for a case, a plain one labelled ``name``."""
    return dict(CASE_STYLE.get(name, dict(color="tab:blue", ls="-", label=name)))


def _figure(figsize: tuple[float, float]) -> Figure:
    from matplotlib.figure import Figure

    return Figure(figsize=figsize)


def _subplots(figsize: tuple[float, float]) -> tuple[Figure, Any]:
    fig = _figure(figsize)
    return fig, fig.subplots()


def _legend(ax: Any) -> None:
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8)


#: The formats of a figure (each its own file, ``NAME.png``, ``NAME.pdf``): the paper's
#: figures have both.
FORMATS: tuple[str, ...] = ("png", "pdf")
#: The default formats of :func:`run_figures` (``vsasfm run`` and ``vsasfm plot`` of a run;
#: ``--pdf`` adds PDF).
RUN_FORMATS: tuple[str, ...] = ("png",)


def check_formats(formats: tuple[str, ...]) -> tuple[str, ...]:
    """``formats``, checked: a non-empty tuple of :data:`FORMATS` (else a ``ValueError``)."""
    bad = [f for f in formats if f not in FORMATS]
    if bad or not formats:
        raise ValueError(f"formats: {formats!r} (allowed: a non-empty tuple of "
                         f"{', '.join(FORMATS)})")
    return tuple(formats)


def _save(fig: Figure, out: Path, name: str, formats: tuple[str, ...] = FORMATS) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for ext in formats:
        p = out / f"{name}.{ext}"
        fig.savefig(p, dpi=130, bbox_inches="tight")
        paths.append(p)
    return paths


def fig1_lambda(gains: Gains, out: Path) -> list[Path]:
    from ..control.switching import switching_lambda  # (imports the compiled kernels)

    nu = np.linspace(0.0, 2 * gains.nu_bar_T, 400)
    lam = [switching_lambda(v, gains) for v in nu]
    fig, ax = _subplots(figsize=(5, 3))
    ax.plot(nu, lam, "b")
    for v in (gains.nu_T, gains.nu_bar_T):
        ax.axvline(v, color="k", ls="--", lw=0.8)
    ax.set_xlabel("$\\nu$")
    ax.set_ylabel("$\\lambda(\\nu)$")
    ax.set_title("Fig. 1: switching function")
    return _save(fig, out, "fig1_lambda")


def nu_column(tr: dict[str, FloatArray]) -> str:
    """``"nu"`` (the true features' error) when the trace has it, else ``"nu_meas"`` (the
    error the controller saw: a run logged on a real robot)."""
    return "nu" if "nu" in tr else "nu_meas"


def fig2_nu(traces: dict[str, dict[str, FloatArray]], out: Path,
            order: tuple[str, ...] = ("case1", "case2", "case3", "case0"),
            formats: tuple[str, ...] = FORMATS) -> list[Path]:
    fig, ax = _subplots(figsize=(6, 3.5))
    measured = False
    for c in order:
        if c in traces:
            col = nu_column(traces[c])
            measured |= col == "nu_meas"
            ax.plot(traces[c]["t"], traces[c][col], **_style(c))
    ax.set_xlabel("t [s]")
    ax.set_ylabel("$\\nu = \\|e\\|$" + (" (measured features)" if measured else ""))
    ax.set_title("Fig. 2: error norm")
    _legend(ax)
    ax.grid(alpha=0.3)
    return _save(fig, out, "fig2_nu", formats)


def fig3_z(traces: dict[str, dict[str, FloatArray]], out: Path,
           order: tuple[str, ...] = ("case1", "case2", "case1_no_active"),
           formats: tuple[str, ...] = FORMATS) -> list[Path]:
    """``|z| = |chi - chi_hat|`` of the runs in ``order`` that have it (needs ground truth).
    A case 0 or case 3 run is drawn dashed: its observer runs but the controller does not use
    its estimate."""
    fig, ax = _subplots(figsize=(6, 3.5))
    for c in order:
        if c in traces and "z_norm" in traces[c]:
            st = _style(c)
            if c in PASSIVE_OBSERVER:
                st.update(ls=":", label=st["label"] + " (observer not used by the law)")
            z = np.where(traces[c]["z_norm"] > 0.0, traces[c]["z_norm"], np.nan)
            ax.plot(traces[c]["t"], z, **st)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("$\\|z\\| = \\|\\chi - \\hat\\chi\\|$ [1/m]")
    ax.set_yscale("log")
    ax.set_title("Fig. 3: structure estimation error")
    _legend(ax)
    ax.grid(alpha=0.3)
    return _save(fig, out, "fig3_z", formats)


def _phase_segments(ph: FloatArray) -> list[tuple[int, int, int]]:
    segs = []
    start = 0
    for k in range(1, len(ph) + 1):
        if k == len(ph) or ph[k] != ph[start]:
            segs.append((start, min(k + 1, len(ph)), int(ph[start])))
            start = k
    return segs


def _run_label(name: str) -> str:
    return name.replace("case", "case ", 1) if name.startswith("case") else name


def fig4a_trajectory(tr: dict[str, FloatArray], out: Path, n_arrows: int = 25,
                     name: str = "case1", formats: tuple[str, ...] = FORMATS) -> list[Path]:
    fig = _figure((5.5, 5))
    ax = fig.add_subplot(projection="3d")
    P = np.column_stack([tr["px"], tr["py"], tr["pz"]])
    A = np.column_stack([tr["ax"], tr["ay"], tr["az"]])
    ph = tr["phase"]
    for a, b, p in _phase_segments(ph):
        ax.plot(P[a:b, 0], P[a:b, 1], P[a:b, 2], color=PHASE_COLORS.get(p, "k"),
                label=f"phase {p}")
    idx = np.linspace(0, len(P) - 1, n_arrows).astype(int)
    span = float(np.max(np.ptp(P, axis=0))) or 0.1
    ax.quiver(P[idx, 0], P[idx, 1], P[idx, 2], A[idx, 0], A[idx, 1], A[idx, 2],
              length=0.15 * span, color="gray", lw=0.8)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_title(f"Fig. 4a: camera trajectory ({_run_label(name)})")
    h, lab = ax.get_legend_handles_labels()
    uniq = dict(zip(lab, h, strict=False))
    ax.legend(uniq.values(), uniq.keys(), fontsize=8)
    return _save(fig, out, "fig4a_trajectory", formats)


def feature_columns(tr: dict[str, FloatArray]) -> str:
    """``"x"`` (true features ``x_i, y_i``) when the trace has them, else ``"xm"`` (the
    measurements ``xm_i, ym_i``), else ``""``."""
    for p in ("x", "xm"):
        if f"{p}0" in tr:
            return p
    return ""


def fig4b_features(tr: dict[str, FloatArray], out: Path, intr: dict[str, float] | None,
                   s_star: FloatArray | None = None, name: str = "case1",
                   formats: tuple[str, ...] = FORMATS) -> list[Path]:
    """The feature trajectories in the image, coloured by phase; ``o`` the start, ``*`` the
    desired features ``s_star`` (when known). In pixels with the intrinsics ``intr`` (``px,
    py, u0, v0, width, height``), in normalized coordinates without."""
    fig, ax = _subplots(figsize=(5.5, 4.2))
    xp = feature_columns(tr) or "x"
    yp = "ym" if xp == "xm" else "y"
    n = sum(1 for c in tr if c.startswith(xp) and c[len(xp):].isdigit())
    pix = bool(intr) and all(k in intr for k in ("px", "py", "u0", "v0", "width", "height"))  # type: ignore[operator]

    def to_img(x: Any, y: Any) -> tuple[Any, Any]:
        if pix:
            assert intr is not None
            return intr["u0"] + intr["px"] * x, intr["v0"] + intr["py"] * y
        return x, y

    ph = tr["phase"]
    for i in range(n):
        u, v = to_img(tr[f"{xp}{i}"], tr[f"{yp}{i}"])
        for a, b, p in _phase_segments(ph):
            ax.plot(u[a:b], v[a:b], color=PHASE_COLORS.get(p, "k"), lw=1.2)
        if len(u):
            ax.plot(u[0], v[0], "ko", ms=4)
    star = s_star is not None and len(s_star) == n
    if star:
        assert s_star is not None
        for i in range(n):
            us, vs = to_img(s_star[i][0], s_star[i][1])
            ax.plot(us, vs, "k*", ms=9)
    if pix:
        assert intr is not None
        ax.set_xlim(0, intr["width"])
        ax.set_ylim(intr["height"], 0)
        ax.set_xlabel("u [px]")
        ax.set_ylabel("v [px]")
    else:
        ax.invert_yaxis()
        ax.set_xlabel("x (normalized)")
        ax.set_ylabel("y (normalized)")
    ax.set_aspect("equal")
    what = "measured features" if xp == "xm" else "features"
    ax.set_title(f"Fig. 4b: {what} in the image ({_run_label(name)}); o start"
                 + (", * desired" if star else ""))
    return _save(fig, out, "fig4b_features", formats)


def _window_ylim(ax: Any, curves: list[tuple[FloatArray, FloatArray]], lo: float,
                 hi: float, margin: float = 1.15) -> None:
    """y range ``[0, margin * max]`` of the curves inside the time window ``[lo, hi]``."""
    top = 0.0
    for t, y in curves:
        sel = (t >= lo) & (t <= hi) & np.isfinite(y)
        if sel.any():
            top = max(top, float(np.max(y[sel])))
    if top > 0.0:
        ax.set_ylim(0, margin * top)


def fig5(traces: dict[str, dict[str, FloatArray]], summaries: dict[str, dict[str, Any]],
         out: Path, k_p: float = 0.16, k_v: float = 0.8) -> list[Path]:
    paths = []
    for key, ylabel, name, fn in (
        ("nu", "$\\nu$", "fig5a_nu_switch", lambda x: x),
        ("delta_sq", "$\\|\\delta\\|$", "fig5b_delta", np.sqrt),
    ):
        fig, ax = _subplots(figsize=(6, 3.5))
        curves = []
        for c in ("case1", "case1_no_phase2"):
            if c in traces:
                y = fn(traces[c][key])
                curves.append((traces[c]["t"], y))
                ax.plot(traces[c]["t"], y, **CASE_STYLE[c])
                t3 = summaries.get(c, {}).get("t_phase3_s")
                if key == "nu" and t3 is not None:
                    _plot_nu12(ax, traces[c], t3, CASE_STYLE[c]["color"], k_p, k_v)
        s1 = summaries.get("case1", {})
        for k in ("t_phase2_s", "t_phase3_s"):
            if s1.get(k) is not None:
                ax.axvline(s1[k], color="tab:blue", lw=0.8)
        s2 = summaries.get("case1_no_phase2", {})
        if s2.get("t_phase3_s") is not None:
            ax.axvline(s2["t_phase3_s"], color="m", lw=0.8, ls=":")
        ax.set_xlabel("t [s]")
        ax.set_ylabel(ylabel)
        ax.set_title("Fig. 5" + ("a" if key == "nu" else "b") + ": with / without phase 2")
        ts = [v for v in (s1.get("t_phase2_s"), s2.get("t_phase3_s")) if v is not None]
        if ts:
            lo, hi = max(0.0, min(ts) - 4.0), min(ts) + 10.0
            ax.set_xlim(lo, hi)
            # the y range of what is inside the window (the start of the run, outside it,
            # would squash the curves: |delta| is largest at t = 0); for nu, room above
            # case 1 for the overshoot of the run without phase 2
            if key == "nu":
                _window_ylim(ax, curves[:1], lo, np.inf, margin=1.5)
            else:
                _window_ylim(ax, curves, lo, hi)
        _legend(ax)
        ax.grid(alpha=0.3)
        paths += _save(fig, out, name)
    return paths


def fig5c_departure(traces: dict[str, dict[str, FloatArray]],
                    summaries: dict[str, dict[str, Any]], out: Path, k_p: float,
                    k_v: float) -> list[Path]:
    """``nu(t) - nu_12(t)`` after the switch to (9): the property of Lemma 1.1."""
    fig, ax = _subplots(figsize=(6, 3.5))
    for c in ("case1", "case1_no_phase2"):
        t3 = summaries.get(c, {}).get("t_phase3_s")
        sol = None if c not in traces or t3 is None else _nu12_after(traces[c], t3, k_p, k_v)
        if sol is None:
            continue
        k, nu12 = sol
        t = traces[c]["t"]
        ax.plot(t[k:] - t[k], traces[c]["nu"][k:] - nu12, **CASE_STYLE[c])
    ax.axhline(0.0, color="k", lw=0.6, label="(12) followed exactly")
    ax.set_xlabel("time since the switch to (9) [s]")
    ax.set_ylabel("$\\nu - \\nu_{(12)}$")
    ax.set_title("Fig. 5c: departure of $\\nu$ from (12) after the switch")
    _legend(ax)
    ax.grid(alpha=0.3)
    return _save(fig, out, "fig5c_departure")


def _nu12_after(tr: dict[str, FloatArray], t_sw: float, k_p: float,
                k_v: float) -> tuple[int, FloatArray] | None:
    """``(k, nu_12)``: the solution of [P] Eq. (12) from (nu, nu_dot) at the switch sample k."""
    from .metrics import derivative, second_order_response

    t = tr["t"]
    k = int(np.searchsorted(t, t_sw - 1e-9))
    if k >= len(t) - 1:
        return None
    return k, second_order_response(t[k:] - t[k], tr["nu"][k], derivative(t, tr["nu"], k),
                                    k_p, k_v)


def _plot_nu12(ax: Any, tr: dict[str, FloatArray], t_sw: float, color: str, k_p: float,
               k_v: float) -> None:
    """Dotted: the solution of [P] Eq. (12) from (nu, nu_dot) at the switch (Lemma 1.1)."""
    sol = _nu12_after(tr, t_sw, k_p, k_v)
    if sol is None:
        return
    k, nu12 = sol
    ax.plot(tr["t"][k:], nu12, color=color, ls=":", lw=1.2, label="(12) from the switch")


def _gains_of(g: dict[str, Any]) -> Gains:
    return Gains(**{k: g[k] for k in ("k_p", "k_v", "k_d1", "k_d2", "k_sigma", "nu_T",
                                      "nu_bar_T", "delta_T")})


def paper_figures(out_dir: Path, traces: dict[str, dict[str, FloatArray]],
                  summaries: dict[str, dict[str, Any]], config: dict[str, Any],
                  s_star: FloatArray | None = None, fig_dir: Path | None = None) -> list[Path]:
    """Fig. 1-5 into ``out_dir/figures`` (or ``fig_dir``) from the traces of a ``vsasfm
    paper`` run."""
    fdir = Path(out_dir) / "figures" if fig_dir is None else Path(fig_dir)
    g = config["gains"]
    paths = fig1_lambda(_gains_of(g), fdir)
    paths += fig2_nu(traces, fdir)
    paths += fig3_z(traces, fdir)
    if "case1" in traces:
        paths += fig4a_trajectory(traces["case1"], fdir)
        paths += fig4b_features(traces["case1"], fdir, config["sensing"], s_star)
    paths += fig5(traces, summaries, fdir, g["k_p"], g["k_v"])
    paths += fig5c_departure(traces, summaries, fdir, g["k_p"], g["k_v"])
    return paths


#: The columns each single-run figure needs (one of the alternatives of a tuple).
FIGURE_NEEDS: dict[str, tuple[tuple[str, ...], ...]] = {
    "fig2_nu": (("t",), ("nu", "nu_meas")),
    "fig3_z": (("t",), ("z_norm",)),
    "fig4a_trajectory": (("t",), ("px",), ("py",), ("pz",), ("ax",), ("ay",), ("az",),
                         ("phase",)),
    "fig4b_features": (("t",), ("x0", "xm0"), ("phase",)),
}

#: Why a figure is not drawn, when its columns are missing (one line each).
_SKIP_REASON = {
    "fig2_nu": "no nu / nu_meas column",
    "fig3_z": "no ground truth (no z_norm column: the true depths are unknown)",
    "fig4a_trajectory": "no world pose of the camera (no px..az columns)",
    "fig4b_features": "no feature columns (x_i or xm_i)",
}


def finite_rows(tr: dict[str, FloatArray], where: str, notes: list[str] | None
                ) -> dict[str, FloatArray]:
    """The rows of a trace whose every value is finite (a row with a NaN or an infinity --
    a logged gap, a damaged file -- is not drawn; ``notes`` says how many). Fewer than two
    finite rows: a :class:`~vsasfm.errors.ConfigError` (nothing to draw)."""
    from ..errors import ConfigError

    cols = list(tr)
    if not cols:
        return tr
    ok = np.all(np.isfinite(np.column_stack([tr[c] for c in cols])), axis=1)
    n_bad = int(ok.size - np.count_nonzero(ok))
    if n_bad == 0:
        return tr
    if np.count_nonzero(ok) < 2:
        raise ConfigError(f"run_dir: {where}: {n_bad} of {ok.size} rows have non-finite "
                          "values (NaN or inf); fewer than 2 rows left to draw")
    if notes is not None:
        notes.append(f"{where}: {n_bad} of {ok.size} rows with non-finite values (NaN or "
                     "inf) not drawn")
    return {c: v[ok] for c, v in tr.items()}


def _supports(tr: dict[str, FloatArray], fig: str) -> bool:
    return all(any(c in tr for c in alt) for alt in FIGURE_NEEDS[fig])


@dataclass(frozen=True)
class RunData:
    """What the figures of one saved run are drawn from (:func:`load_run_data`): its finite
    rows, summary, configuration, RunLogger metadata and the name its figures show."""

    run_dir: Path
    trace: dict[str, FloatArray]
    summary: dict[str, Any]
    config: dict[str, Any]
    metadata: dict[str, Any]
    name: str


def load_run_data(run_dir: Path, notes: list[str]) -> RunData | None:
    """The data of the saved run ``run_dir`` for :func:`draw_run_figure`; ``None`` when its
    trace has no rows (``notes`` says so). Rows with a non-finite value are dropped
    (:func:`finite_rows`, a note)."""
    from .io import load_run

    run_dir = Path(run_dir)
    tr, summ, cfg = load_run(run_dir)
    meta = _metadata(run_dir)
    name = str(summ.get("run") or summ.get("case") or meta.get("name") or "run")
    if len(tr.get("t", ())) == 0:
        notes.append(f"no figures: {run_dir / 'trace.csv'} has no rows")
        return None
    tr = finite_rows(tr, str(run_dir / "trace.csv"), notes)
    return RunData(run_dir, tr, summ, cfg, meta, name)


def draw_run_figure(data: RunData, fig: str, fdir: Path, notes: list[str],
                    formats: tuple[str, ...] = RUN_FORMATS) -> list[Path]:
    """Draw the single-run figure ``fig`` (a key of :data:`FIGURE_NEEDS`) of ``data`` into
    ``fdir``, one file per format; a figure the data do not support is not drawn, why is
    appended to ``notes``."""
    tr, name = data.trace, data.name
    if not _supports(tr, fig):
        notes.append(f"{fig}: not drawn, {_SKIP_REASON[fig]}")
        return []
    if fig == "fig2_nu":
        return fig2_nu({name: tr}, fdir, order=(name,), formats=formats)
    if fig == "fig3_z":
        return fig3_z({name: tr}, fdir, order=(name,), formats=formats)
    if fig == "fig4a_trajectory":
        return fig4a_trajectory(tr, fdir, name=name, formats=formats)
    s_star = data.summary.get("s_star", data.metadata.get("s_star"))
    star = None if s_star is None else np.asarray(s_star, dtype=np.float64)
    if star is None:
        notes.append("fig4b_features: no desired markers (no s_star in summary.json)")
    return fig4b_features(tr, fdir, data.config.get("sensing"), star, name=name,
                          formats=formats)


def run_figures(run_dir: Path, notes: list[str] | None = None,
                fig_dir: Path | None = None,
                formats: tuple[str, ...] = RUN_FORMATS) -> list[Path]:
    """The figures one saved run's data support (``vsasfm run`` / ``vsasfm plot RUN_DIR``),
    into ``run_dir/figures``: Fig. 2 (``nu``, or ``nu_meas`` on a run logged from a real
    robot), Fig. 3 (needs ground truth: ``z_norm``), Fig. 4a (needs the camera's world pose)
    and Fig. 4b (true or measured features; ``*`` at the desired features when the summary or
    the metadata record ``s_star``; pixels when the configuration has the intrinsics).

    A figure the data do not support is not drawn; why is appended to ``notes`` (one line
    per figure). ``fig_dir``: where to write them instead (``vsasfm plot`` stages them).
    ``formats``: the files of each figure (:data:`RUN_FORMATS`: PNG; ``("png", "pdf")``
    adds PDF). One figure after the other in this process;
    :meth:`~vsasfm.experiments.figure_pool.FigurePool.run_figures` draws the same files in
    worker processes.
    """
    formats = check_formats(formats)
    run_dir = Path(run_dir)
    fdir = run_dir / "figures" if fig_dir is None else Path(fig_dir)
    notes = [] if notes is None else notes
    data = load_run_data(run_dir, notes)
    paths: list[Path] = []
    if data is None:
        return paths
    for fig in FIGURE_NEEDS:
        paths += draw_run_figure(data, fig, fdir, notes, formats)
    return paths


def _metadata(run_dir: Path) -> dict[str, Any]:
    import json

    p = run_dir / "metadata.json"
    if not p.is_file():
        return {}
    try:
        m = json.loads(p.read_text())
    except (OSError, ValueError):
        return {}
    return m if isinstance(m, dict) else {}
