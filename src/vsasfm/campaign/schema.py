"""The sweep file: its schema, validation and the validated :class:`Sweep`.

Sweep file (TOML)
-----------------
::

    [sweep]
    name = "robustness"        # [A-Za-z0-9_.-]+, used in the report
    n_runs = 1000              # number of initial-pose draws i = 0 .. n_runs-1
    seed = 2014                # sweep seed (>= 0)
    cases = ["case0", "case1"] # subset of simulator.CASE_SPECS, no duplicates
    batch_size = 8             # runs per Dask task (rounded up to whole pose/grid groups)
    retries = 2                # Dask retries of a failing task (then: "task_error" rows)
    success_nu_ratio = 0.01    # success needs nu_final < success_nu_ratio * nu0
    max_redraws = 1000         # infeasible draws tolerated per pose index

    [base]                     # run-config overrides, same sections/keys as a run config,
    run.duration_s = 30.0      # validated by vsasfm.sim.config.merge; run.case and run.seed
    sensing.noise_px = 0.5     # are set per run and may not appear here
    scene.init_translation_m = [0.0, 0.0, -0.15]

    [domain]                   # random initial pose around the base pose (uniform, per axis)
    translation_m = { x = [-0.02, 0.02], y = [-0.02, 0.02], z = [-0.03, 0.03] }
    rotation_deg  = { x = [-3.0, 3.0], y = [-3.0, 3.0], z = [-10.0, 10.0] }

    [grid]                     # optional cartesian product over run-config keys
    "gains.k_sigma" = [0.5, 0.85, 1.2]
    "observer.alpha" = [500.0, 1500.0]

A run is ``(pose draw i, grid point g, case c)``; every sweep therefore has
``n_runs * n_grid_points * len(cases)`` runs (their ids and configurations:
:mod:`vsasfm.campaign.plan`).

``[domain]`` bounds: ``lo <= hi``, ``|lo|, |hi| <= 1 m`` for translations and ``<= 90 deg``
for rotations; an axis left out has the range ``[0, 0]`` (how a pose is drawn from the
domain: :mod:`vsasfm.campaign.plan`).
"""

from __future__ import annotations

import copy
import itertools
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..sim.config import (
    SCHEMA,
    ConfigError,
    _resolve_file_paths,
    _short,
    defaults,
    merge,
    read_toml,
)
from ..sim.types import CASE_SPECS

_NAME_RE = re.compile(r"^[A-Za-z0-9_.-]+$")


@dataclass(frozen=True)
class Field:
    type: type
    default: Any  # _REQUIRED for mandatory keys
    doc: str
    allowed: str


_REQUIRED = object()

#: The most runs of a sweep (``n_runs`` x grid points x cases): every run's resolved
#: configuration is planned in memory first (about 5 kB each).
MAX_RUNS = 100_000

#: Keys of the ``[sweep]`` table.
SWEEP_SCHEMA: dict[str, Field] = {
    "name": Field(str, _REQUIRED, "sweep name", "[A-Za-z0-9_.-]+, at most 100 characters"),
    "n_runs": Field(int, _REQUIRED, "number of initial-pose draws",
                    f"integer > 0 and <= {MAX_RUNS}"),
    "seed": Field(int, 0, "sweep seed", "integer >= 0 and <= 2**63 - 1"),
    "cases": Field(list, _REQUIRED, "cases run for every pose and grid point",
                   "non-empty list of distinct names among " + ", ".join(CASE_SPECS)),
    "batch_size": Field(int, 8, "runs per task (rounded up to whole groups)",
                        "integer > 0 and <= 10000"),
    "retries": Field(int, 2, "Dask retries of a failing task", "integer >= 0 and <= 100"),
    "success_nu_ratio": Field(float, 0.01, "success: nu_final < ratio * nu0", "0 < x < 1"),
    "max_redraws": Field(int, 1000, "infeasible draws tolerated per pose",
                         "integer > 0 and <= 10000"),
}

#: Top-level tables of a sweep file.
SWEEP_TABLES = ("sweep", "base", "domain", "grid")
#: ``[domain]`` keys, axis names and bounds.
DOMAIN_KEYS = {"translation_m": 1.0, "rotation_deg": 90.0}
AXES = ("x", "y", "z")
#: Run-config keys set per run, hence not allowed in ``[base]`` / ``[grid]``.
PER_RUN_KEYS = {"run.case": "set by [sweep] cases", "run.seed": "derived from [sweep] seed"}
POSE_KEYS = {"scene.init_translation_m": "drawn from [domain]",
             "scene.init_rotation_deg": "drawn from [domain]"}


def _finite_num(x: int | float) -> bool:
    """``x`` is a finite number a float can hold (a huge integer is not)."""
    try:
        return math.isfinite(float(x))
    except OverflowError:
        return False


def _err(key: str, msg: str) -> ConfigError:
    return ConfigError(f"{key}: {msg}")


def _check_field(name: str, f: Field, v: Any) -> Any:
    key = f"sweep.{name}"
    if f.type is int:
        if isinstance(v, bool) or not isinstance(v, int):
            raise _err(key, f"expected an integer ({f.allowed}), got {_short(v)}")
    elif f.type is float:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not _finite_num(v):
            raise _err(key, f"expected a number ({f.allowed}), got {_short(v)}")
        v = float(v)
    elif f.type is str:
        if not isinstance(v, str):
            raise _err(key, f"expected a string ({f.allowed}), got {_short(v)}")
    elif f.type is list and not isinstance(v, list):
        raise _err(key, f"expected a list ({f.allowed}), got {_short(v)}")
    ok = {
        "name": lambda x: bool(_NAME_RE.match(x)) and len(x) <= 100,
        "n_runs": lambda x: 0 < x <= MAX_RUNS,
        "seed": lambda x: 0 <= x <= 2**63 - 1,
        "batch_size": lambda x: 0 < x <= 10_000,
        "retries": lambda x: 0 <= x <= 100,
        "success_nu_ratio": lambda x: 0.0 < x < 1.0,
        "max_redraws": lambda x: 0 < x <= 10_000,
        "cases": lambda x: (len(x) > 0 and all(isinstance(c, str) and c in CASE_SPECS for c in x)
                            and len(set(x)) == len(x)),
    }[name]
    if not ok(v):
        raise _err(key, f"{_short(v)} is not allowed (allowed: {f.allowed})")
    return list(v) if f.type is list else v


@dataclass(frozen=True)
class Sweep:
    """A validated sweep (see the module docstring for the file format)."""

    name: str
    n_runs: int
    seed: int
    cases: tuple[str, ...]
    batch_size: int
    retries: int
    success_nu_ratio: float
    max_redraws: int
    base_overrides: dict[str, dict[str, Any]]
    base_config: dict[str, dict[str, Any]]
    domain: dict[str, dict[str, tuple[float, float]]]
    grid: tuple[tuple[str, tuple[Any, ...]], ...]
    spec: dict[str, Any] = field(repr=False)

    @property
    def grid_keys(self) -> list[str]:
        return [k for k, _ in self.grid]

    def grid_points(self) -> list[dict[str, Any]]:
        """The cartesian product of ``[grid]`` (one empty point without a grid)."""
        if not self.grid:
            return [{}]
        keys = self.grid_keys
        return [dict(zip(keys, vals, strict=True))
                for vals in itertools.product(*(v for _, v in self.grid))]

    @property
    def n_total(self) -> int:
        return self.n_runs * len(self.grid_points()) * len(self.cases)

    def case_order(self) -> list[str]:
        """Execution order inside a group: ``case0`` first (the reference of nu_match_s)."""
        return sorted(self.cases, key=lambda c: (c != "case0", self.cases.index(c)))


def flatten_keys(tab: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """A nested TOML table as dotted keys: ``{"gains": {"k_p": 1}}`` -> ``{"gains.k_p": 1}``
    (the grid of a sweep file, the base and dimensions of a study file)."""
    out: dict[str, Any] = {}
    for k, v in tab.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(flatten_keys(v, key + "."))
        else:
            out[key] = v
    return out


def _nest(flat: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    out: dict[str, dict[str, Any]] = {}
    for key, v in flat.items():
        sec, name = key.split(".", 1)
        out.setdefault(sec, {})[name] = v
    return out


def _read_spec(path_or_dict: str | Path | Mapping[str, Any]) -> dict[str, Any]:
    if isinstance(path_or_dict, Mapping):
        return copy.deepcopy(dict(path_or_dict))
    p = Path(path_or_dict)
    if not p.is_file():
        raise ConfigError(f"sweep: {str(p)!r} is a folder (allowed: a TOML file)"
                          if p.is_dir() else f"sweep: no such file {str(p)!r}")
    raw = read_toml(p, "sweep")
    folder = p.resolve().parent  # a relative URDF or calibration: the sweep file's folder,
    base = raw.get("base")      # as in a configuration file (not the current directory)
    if isinstance(base, dict):
        _resolve_file_paths(base, folder)
    grid = raw.get("grid")
    if isinstance(grid, Mapping):
        flat = flatten_keys(grid)
        for key in ("robot.urdf", "sensing.calibration"):
            vals = flat.get(key)
            if isinstance(vals, list):
                sec, name = key.split(".")
                flat[key] = []
                for v in vals:
                    one = {sec: {name: v}}
                    _resolve_file_paths(one, folder)
                    flat[key].append(one[sec][name])
        raw["grid"] = flat
    return raw


def load_sweep(path_or_dict: str | Path | Mapping[str, Any]) -> Sweep:
    """Read and validate a sweep file (or an equivalent nested dict).

    Raises :class:`ConfigError` naming the offending key and the allowed values.
    """
    raw = _read_spec(path_or_dict)
    for k in raw:
        if k not in SWEEP_TABLES:
            raise _err(k, f"unknown table (allowed: {', '.join(SWEEP_TABLES)})")
    for k in SWEEP_TABLES:
        if k in raw and not isinstance(raw[k], Mapping):
            raise _err(k, f"expected a table, got {_short(raw[k])}")
    if "sweep" not in raw:
        raise _err("sweep", "missing table [sweep] (keys: " + ", ".join(SWEEP_SCHEMA) + ")")

    # [sweep]
    sw_raw = raw["sweep"]
    for k in sw_raw:
        if k not in SWEEP_SCHEMA:
            raise _err(f"sweep.{k}", f"unknown key (allowed in [sweep]: "
                       f"{', '.join(SWEEP_SCHEMA)})")
    sw: dict[str, Any] = {}
    for k, f in SWEEP_SCHEMA.items():
        if k not in sw_raw:
            if f.default is _REQUIRED:
                raise _err(f"sweep.{k}", f"missing (required; allowed: {f.allowed})")
            sw[k] = f.default
        else:
            sw[k] = _check_field(k, f, sw_raw[k])

    # [base]
    base_raw = raw.get("base", {})
    for sec, vals in base_raw.items():
        if isinstance(vals, Mapping):
            for name in vals:
                full = f"{sec}.{name}"
                if full in PER_RUN_KEYS:
                    raise _err(f"base.{full}", f"not allowed in [base] ({PER_RUN_KEYS[full]})")
    try:
        base_cfg = merge(defaults(), base_raw)
    except ConfigError as exc:
        raise ConfigError(f"base.{exc}") from None
    base_over = {sec: {k: base_cfg[sec][k] for k in vals} for sec, vals in base_raw.items()}

    # [domain]
    dom_raw = raw.get("domain", {})
    domain: dict[str, dict[str, tuple[float, float]]] = {}
    for k in dom_raw:
        if k not in DOMAIN_KEYS:
            raise _err(f"domain.{k}", f"unknown key (allowed in [domain]: "
                       f"{', '.join(DOMAIN_KEYS)})")
    for k, bound in DOMAIN_KEYS.items():
        tab = dom_raw.get(k, {})
        if not isinstance(tab, Mapping):
            raise _err(f"domain.{k}", f"expected a table {{ x = [lo, hi], y = [lo, hi], "
                       f"z = [lo, hi] }}, got {_short(tab)}")
        unit = "m" if k.endswith("_m") else "deg"
        axes: dict[str, tuple[float, float]] = {}
        for ax in tab:
            if ax not in AXES:
                raise _err(f"domain.{k}.{ax}", f"unknown axis (allowed: {', '.join(AXES)})")
        for ax in AXES:
            v = tab.get(ax, [0.0, 0.0])
            key = f"domain.{k}.{ax}"
            if (not isinstance(v, list) or len(v) != 2
                    or any(isinstance(x, bool) or not isinstance(x, (int, float))
                           or not _finite_num(x) for x in v)):
                raise _err(key, f"expected [lo, hi] (2 finite numbers, {unit}), got {_short(v)}")
            lo, hi = float(v[0]), float(v[1])
            if lo > hi:
                raise _err(key, f"lo > hi in {v!r} (allowed: lo <= hi)")
            if max(abs(lo), abs(hi)) > bound:
                raise _err(key, f"{v!r} out of range (allowed: |lo|, |hi| <= {bound} {unit})")
            axes[ax] = (lo, hi)
        domain[k] = axes

    # [grid]
    grid_flat = flatten_keys(raw.get("grid", {}))
    grid: list[tuple[str, tuple[Any, ...]]] = []
    for key, vals in grid_flat.items():
        gkey = f"grid.{key}"
        if "." not in key:
            raise _err(gkey, "expected a run-config key 'section.key' (sections: "
                       f"{', '.join(SCHEMA)})")
        sec, name = key.split(".", 1)
        if sec not in SCHEMA:
            raise _err(gkey, f"unknown section {sec!r} (allowed: {', '.join(SCHEMA)})")
        if name not in SCHEMA[sec]:
            raise _err(gkey, f"unknown key (allowed in [{sec}]: {', '.join(SCHEMA[sec])})")
        if key in PER_RUN_KEYS or key in POSE_KEYS:
            why = PER_RUN_KEYS.get(key) or POSE_KEYS[key]
            raise _err(gkey, f"cannot be gridded ({why})")
        if SCHEMA[sec][name].type is list:
            raise _err(gkey, "list-valued keys cannot be gridded")
        if not isinstance(vals, list) or not 0 < len(vals) <= 10_000:
            raise _err(gkey, f"expected a non-empty list of at most 10000 values, got "
                       f"{_short(vals)}")
        coerced = []
        for v in vals:
            try:
                merged = merge(base_cfg, {sec: {name: v}})
            except ConfigError as exc:
                raise ConfigError(f"grid.{exc}") from None
            coerced.append(merged[sec][name])
        if len(set(map(repr, coerced))) != len(coerced):
            raise _err(gkey, f"duplicate values in {_short(vals)}")
        grid.append((key, tuple(coerced)))
    n_points = math.prod(len(v) for _, v in grid)
    n_total = sw["n_runs"] * n_points * len(sw["cases"])
    if n_total > MAX_RUNS:
        raise _err("sweep.n_runs", f"{sw['n_runs']} pose draws x {n_points} grid points x "
                   f"{len(sw['cases'])} cases = {n_total} runs (allowed: at most {MAX_RUNS} "
                   "runs in one sweep)")
    for point in (dict(zip([k for k, _ in grid], p, strict=True))
                  for p in itertools.product(*(v for _, v in grid))):
        try:
            merge(base_cfg, _nest(point))
        except ConfigError as exc:
            raise ConfigError(f"grid: point {point} is inconsistent ({exc})") from None

    spec = {
        "sweep": sw,
        "base": base_over,
        "domain": {k: {ax: list(r) for ax, r in v.items()} for k, v in domain.items()},
        "grid": {k: list(v) for k, v in grid},
    }
    return Sweep(name=sw["name"], n_runs=sw["n_runs"], seed=sw["seed"],
                 cases=tuple(sw["cases"]), batch_size=sw["batch_size"], retries=sw["retries"],
                 success_nu_ratio=sw["success_nu_ratio"], max_redraws=sw["max_redraws"],
                 base_overrides=base_over, base_config=base_cfg, domain=domain,
                 grid=tuple(grid), spec=spec)


def with_overrides(path_or_dict: str | Path | Mapping[str, Any],
                   overrides: list[str] | None) -> dict[str, Any]:
    """The sweep file's tables with ``TABLE.key=value`` overrides applied (``vsasfm sweep
    --set``), not yet validated (:func:`load_sweep` validates the result as a file).

    ``sweep.n_runs=50``, ``base.sensing.noise_px=0.5``, ``domain.rotation_deg.z=[-5, 5]``,
    ``grid.gains.k_sigma=[0.5, 1.0]``; the value in TOML syntax (a bare word is a string).
    """
    from ..sim.config import parse_override

    raw = _read_spec(path_or_dict)
    for text in overrides or []:
        table, rest, value = parse_override(text)
        if table not in SWEEP_TABLES:
            raise _err(f"--set {text}", f"unknown table {table!r} (allowed: "
                       f"{', '.join(SWEEP_TABLES)})")
        tab = raw.setdefault(table, {})
        if not isinstance(tab, dict):
            raise _err(table, f"expected a table, got {tab!r}")
        if table == "grid":  # grid keys are run-config keys "section.key"
            flat = flatten_keys(tab)
            flat[rest] = value
            raw["grid"] = flat
            continue
        *parents, leaf = rest.split(".")
        if table == "sweep" and parents:
            raise _err(f"--set {text}", "expected sweep.KEY=VALUE (keys: "
                       + ", ".join(SWEEP_SCHEMA) + ")")
        for p in parents:
            nxt = tab.setdefault(p, {})
            if not isinstance(nxt, dict):
                raise _err(f"{table}.{p}", f"expected a table, got {nxt!r}")
            tab = nxt
        tab[leaf] = value
    return raw
