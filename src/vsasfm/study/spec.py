"""The study file: its format, validation and the validated :class:`Study`.

A study is a set of *parts*, each a cartesian product of run-configuration values (its
*dimensions*) run for a list of cases, from the part's base start and optionally from a
sweep of starts drawn around it. A part's ``kind`` names the analysis that turns its runs
into the tables, figures and numbers of the page (:mod:`vsasfm.study.analysis`).

Study file (TOML), ``configs/studies/NAME.toml``
------------------------------------------------
::

    [study]
    name = "findings"                 # [A-Za-z0-9_.-]+
    description = "..."
    template = "findings.md.in"       # the page's template, relative to this file
    page = "docs/findings.md"         # published page, relative to the project root (the
    figures = "docs/figures_findings" #   folder holding configs/); optional both
    success_nu_ratio = 0.01           # success: nu_final < ratio * nu0 (as a sweep's)

    [reduced]                         # what --reduced changes (CI)
    n_runs = 2                        # draws of every sweep of starts
    duration_s = 6.0                  # run.duration_s of every run
    max_values = 2                    # each dimension keeps its first and last values

    [[part]]
    name = "decomposition"            # [A-Za-z0-9_]+, unique
    kind = "decomposition"            # one of KINDS
    cases = ["case0", "case1_no_active", "case1"]
    requires = []                     # run-config keys the part needs; if one is not in
                                      # this build's schema the part is skipped, with a note
                                      # (a key of the part this build lacks must be listed
                                      # here; the keys it has are validated all the same)
    traces = false                    # keep the traces of the base-start runs
    [part.base]                       # run-config overrides (as a sweep's [base])
    run.duration_s = 30.0
    [part.dims]                       # dimensions: run-config key -> list of values
    "gains.k_sigma" = [0.85, 2.5]
    "scene.init_rotation_deg[2]" = [0.0, 90.0]   # component 2 of a list key
    "scene.init_translation_m*" = [0.5, 1.0]     # a list key scaled by each factor
    [part.starts]                     # optional sweep of starts (as a sweep's [domain])
    n_runs = 30
    seed = 14
    translation_m = { x = [-0.03, 0.03], y = [-0.03, 0.03], z = [-0.03, 0.03] }
    rotation_deg = { x = [-5.0, 5.0], y = [-5.0, 5.0], z = [-15.0, 15.0] }

Every key, dimension and value is validated against :data:`vsasfm.sim.config.SCHEMA` at
load time (every point of every part is merged into a run configuration): a bad one is a
:class:`~vsasfm.errors.ConfigError` naming it (``part.NAME.dims."gains.k_foo": unknown
key ...``), before anything runs or is written.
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

from ..campaign.schema import AXES, DOMAIN_KEYS, MAX_RUNS, PER_RUN_KEYS, flatten_keys
from ..sim.config import SCHEMA, ConfigError, defaults, merge, read_toml
from ..sim.types import CASE_SPECS

#: The profile of a study's runs (:mod:`vsasfm.sim.profiles`): the findings study measures
#: [P]'s strategy and its variants against the paper as printed.
STUDY_PROFILE = "paper"

#: Analyses a part can ask for (:mod:`vsasfm.study.analysis`).
KINDS = ("decomposition", "strategies", "case2_map", "phase2_map", "near_goal", "claims")
STUDY_KEYS = ("name", "description", "template", "page", "figures", "success_nu_ratio")
PART_KEYS = ("name", "kind", "cases", "requires", "traces", "base", "dims", "starts",
             "description")
REDUCED_KEYS = {"n_runs": 2, "duration_s": 6.0, "max_values": 2}
TABLES = ("study", "reduced", "part")
_NAME_RE = re.compile(r"^[A-Za-z0-9_.-]+$")
_PART_RE = re.compile(r"^[A-Za-z0-9_]+$")
_DIM_RE = re.compile(r"^([a-z_]+)\.([A-Za-z0-9_]+)(\[(\d+)\]|\*)?$")
#: Where the shipped study files live, relative to the project root.
STUDY_DIR = Path("configs") / "studies"


@dataclass(frozen=True)
class Dim:
    """One dimension: ``key`` as written (``sec.name``, ``sec.name[i]``, ``sec.name*``)."""

    key: str
    section: str
    name: str
    index: int | None  # component of a list key
    scale: bool  # a scale factor of a list key
    values: tuple[Any, ...]

    def apply(self, cfg: dict[str, dict[str, Any]], value: Any) -> dict[str, dict[str, Any]]:
        """The update ``{section: {name: ...}}`` that sets this dimension to ``value``."""
        if self.index is not None:
            v = list(cfg[self.section][self.name])
            v[self.index] = value
            return {self.section: {self.name: v}}
        if self.scale:
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value):
                raise ConfigError(f"{self.key}: expected a finite scale factor, got {value!r}")
            return {self.section: {self.name: [float(value) * x
                                               for x in cfg[self.section][self.name]]}}
        return {self.section: {self.name: value}}


@dataclass(frozen=True)
class Part:
    name: str
    kind: str
    cases: tuple[str, ...]
    requires: tuple[str, ...]
    traces: bool
    base: dict[str, dict[str, Any]]  # the resolved base run configuration
    dims: tuple[Dim, ...]
    starts: dict[str, Any] | None  # {"n_runs", "seed", "domain": {...}} or None
    description: str = ""
    skipped: str = ""  # why the part does not run in this build ("" if it runs)

    def points(self) -> list[dict[str, Any]]:
        """The cartesian product of the dimensions (one empty point without any)."""
        if not self.dims:
            return [{}]
        return [dict(zip([d.key for d in self.dims], vals, strict=True))
                for vals in itertools.product(*(d.values for d in self.dims))]

    def config_at(self, point: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
        """The run configuration of a point (validated)."""
        cfg = copy.deepcopy(self.base)
        for d in self.dims:
            if d.key in point:
                cfg = merge(cfg, d.apply(cfg, point[d.key]))
        return cfg


@dataclass(frozen=True)
class Study:
    name: str
    description: str
    path: Path | None
    template: Path | None
    page: Path | None
    figures: Path | None
    success_nu_ratio: float
    reduced: bool
    reduced_settings: dict[str, Any]
    parts: tuple[Part, ...]
    spec: dict[str, Any] = field(repr=False)  # the study file's tables, as read

    def running_parts(self) -> list[Part]:
        return [p for p in self.parts if not p.skipped]


def _err(key: str, msg: str) -> ConfigError:
    return ConfigError(f"{key}: {msg}")


def project_root(path: Path) -> Path | None:
    """The project root of a study file in ``ROOT/configs/studies/`` (else ``None``)."""
    p = path.resolve()
    if p.parent.name == STUDY_DIR.name and p.parent.parent.name == STUDY_DIR.parent.name:
        return p.parent.parent.parent
    return None


def study_dirs() -> list[Path]:
    """Where ``vsasfm study NAME`` looks for ``NAME.toml``: ``./configs/studies`` then the
    source checkout's ``configs/studies`` (as ``configs/sweeps``, the study files belong to
    the project, not to the installed package)."""
    here = Path.cwd() / STUDY_DIR
    repo = Path(__file__).resolve().parents[3] / STUDY_DIR
    out = [here]
    if repo.resolve() != here.resolve():
        out.append(repo)
    return out


def find_study(name: str) -> Path:
    """The study file of ``name`` (a path to a ``.toml`` file, or a name in :func:`study_dirs`)."""
    p = Path(name)
    if p.suffix == ".toml":
        if not p.is_file():
            raise _err("study", f"no such file {name!r}")
        return p
    if not _NAME_RE.match(name):
        raise _err("study", f"{name!r} is not a study name (allowed: [A-Za-z0-9_.-]+ or a "
                   ".toml path)")
    for d in study_dirs():
        if (d / f"{name}.toml").is_file():
            return d / f"{name}.toml"
    names = sorted({f.stem for d in study_dirs() if d.is_dir() for f in d.glob("*.toml")})
    raise _err("study", f"unknown study {name!r} (allowed: {', '.join(names) or 'none found'}"
               f"; looked in {', '.join(str(d) for d in study_dirs())})")


def schema_has(key: str) -> bool:
    """Whether ``sec.name`` is a key of this build's run-configuration schema."""
    sec, _, name = key.partition(".")
    return sec in SCHEMA and name in SCHEMA[sec]


def _parse_dim(where: str, key: str, vals: Any, base: dict[str, dict[str, Any]]) -> Dim:
    m = _DIM_RE.match(key)
    if not m:
        raise _err(where, "expected a run-config key 'section.key', 'section.key[i]' or "
                   f"'section.key*' (sections: {', '.join(SCHEMA)})")
    sec, name, suffix, idx = m.group(1), m.group(2), m.group(3), m.group(4)
    if sec not in SCHEMA:
        raise _err(where, f"unknown section {sec!r} (allowed: {', '.join(SCHEMA)})")
    if name not in SCHEMA[sec]:
        raise _err(where, f"unknown key (allowed in [{sec}]: {', '.join(SCHEMA[sec])})")
    full = f"{sec}.{name}"
    if full in PER_RUN_KEYS:
        raise _err(where, f"cannot be a dimension ({PER_RUN_KEYS[full]}; list cases in "
                   "'cases')")
    k = SCHEMA[sec][name]
    index = int(idx) if idx is not None else None
    scale = suffix == "*"
    if (index is not None or scale) and (k.type is not list or k.item_length is not None):
        raise _err(where, f"[i] and * apply to list-of-number keys; {full} is not one")
    if index is not None and index >= len(base[sec][name]):
        raise _err(where, f"index {index} out of range (allowed: 0 to "
                   f"{len(base[sec][name]) - 1})")
    if not isinstance(vals, list) or not vals:
        raise _err(where, f"expected a non-empty list of values, got {vals!r}")
    d = Dim(key, sec, name, index, scale, tuple(vals))
    coerced = []
    for v in vals:
        try:
            upd = d.apply(base, v)
            coerced.append(v if index is not None or scale else merge(base, upd)[sec][name])
            merge(base, upd)
        except ConfigError as exc:
            raise ConfigError(f"{where}: value {v!r}: {exc}") from None
    if len(set(map(repr, coerced))) != len(coerced):
        raise _err(where, f"duplicate values in {vals!r}")
    return Dim(key, sec, name, index, scale, tuple(coerced))


def _parse_starts(where: str, raw: Any) -> dict[str, Any]:
    if not isinstance(raw, Mapping):
        raise _err(where, f"expected a table, got {raw!r}")
    allowed = ("n_runs", "seed", *DOMAIN_KEYS)
    for k in raw:
        if k not in allowed:
            raise _err(f"{where}.{k}", f"unknown key (allowed: {', '.join(allowed)})")
    n = raw.get("n_runs")
    if isinstance(n, bool) or not isinstance(n, int) or n <= 0:
        raise _err(f"{where}.n_runs", f"expected an integer > 0, got {n!r}")
    seed = raw.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise _err(f"{where}.seed", f"expected an integer >= 0, got {seed!r}")
    domain: dict[str, dict[str, list[float]]] = {}
    for k, bound in DOMAIN_KEYS.items():
        tab = raw.get(k, {})
        if not isinstance(tab, Mapping):
            raise _err(f"{where}.{k}", f"expected a table {{ x = [lo, hi], ... }}, got {tab!r}")
        for ax in tab:
            if ax not in AXES:
                raise _err(f"{where}.{k}.{ax}", f"unknown axis (allowed: {', '.join(AXES)})")
        axes = {}
        for ax in AXES:
            v = tab.get(ax, [0.0, 0.0])
            if (not isinstance(v, list) or len(v) != 2
                    or any(isinstance(x, bool) or not isinstance(x, (int, float))
                           or not math.isfinite(x) for x in v)
                    or v[0] > v[1] or max(abs(v[0]), abs(v[1])) > bound):
                raise _err(f"{where}.{k}.{ax}", f"expected [lo, hi] with lo <= hi, "
                           f"|lo|, |hi| <= {bound}, got {v!r}")
            axes[ax] = [float(v[0]), float(v[1])]
        domain[k] = axes
    return {"n_runs": n, "seed": seed, "domain": domain}


def _str_field(where: str, v: Any, default: str = "") -> str:
    if v is None:
        return default
    if not isinstance(v, str):
        raise _err(where, f"expected a string, got {v!r}")
    return v


def _parse_part(i: int, raw: Any, names: set[str], reduced: dict[str, Any] | None) -> Part:
    if not isinstance(raw, Mapping):
        raise _err(f"part[{i}]", f"expected a table, got {raw!r}")
    name = raw.get("name")
    if not isinstance(name, str) or not _PART_RE.match(name):
        raise _err(f"part[{i}].name", f"expected a name [A-Za-z0-9_]+, got {name!r}")
    if name in names:
        raise _err(f"part.{name}", "duplicate part name")
    where = f"part.{name}"
    for k in raw:
        if k not in PART_KEYS:
            raise _err(f"{where}.{k}", f"unknown key (allowed: {', '.join(PART_KEYS)})")
    kind = raw.get("kind")
    if kind not in KINDS:
        raise _err(f"{where}.kind", f"{kind!r} is not allowed (allowed: {', '.join(KINDS)})")
    cases = raw.get("cases")
    if (not isinstance(cases, list) or not cases
            or not all(isinstance(c, str) and c in CASE_SPECS for c in cases)
            or len(set(cases)) != len(cases)):
        raise _err(f"{where}.cases", f"{cases!r} is not allowed (allowed: a non-empty list of "
                   f"distinct names among {', '.join(CASE_SPECS)})")
    requires = raw.get("requires", [])
    if not isinstance(requires, list) or not all(
            isinstance(k, str) and _DIM_RE.match(k) for k in requires):
        raise _err(f"{where}.requires", f"expected a list of 'section.key', got {requires!r}")
    traces = raw.get("traces", False)
    if not isinstance(traces, bool):
        raise _err(f"{where}.traces", f"expected true or false, got {traces!r}")
    desc = _str_field(f"{where}.description", raw.get("description"))
    starts_raw = raw.get("starts")
    starts = None if starts_raw is None else _parse_starts(f"{where}.starts", starts_raw)
    missing = [k for k in requires if not schema_has(k)]
    base_raw = raw.get("base", {})
    dims_raw = raw.get("dims", {})
    for tab, v in (("base", base_raw), ("dims", dims_raw)):
        if not isinstance(v, Mapping):
            raise _err(f"{where}.{tab}", f"expected a table, got {v!r}")
    if missing:
        # what can be checked is: a key this build lacks must be listed in `requires`, a key
        # it has must take valid values (the points cannot be merged without the others)
        for tab, flat_tab in (("base", flatten_keys(base_raw)), ("dims", flatten_keys(dims_raw))):
            for key, vals in flat_tab.items():
                m = _DIM_RE.match(key)
                plain = f"{m.group(1)}.{m.group(2)}" if m else key
                if plain in requires:
                    continue
                where_k = f'{where}.{tab}."{key}"'
                if tab == "base":
                    try:
                        merge(defaults(STUDY_PROFILE), {plain.partition(".")[0]:
                                           {plain.partition(".")[2]: vals}})
                    except ConfigError as exc:
                        raise ConfigError(f"{where}.base.{exc}") from None
                else:
                    _parse_dim(where_k, key, vals, defaults(STUDY_PROFILE))
        note = (f"needs {', '.join(missing)}, which this build's configuration schema does "
                "not have")
        return Part(name, kind, tuple(cases), tuple(requires), traces, defaults(STUDY_PROFILE), (),
                    starts, desc, skipped=note)
    flat = flatten_keys(base_raw)
    for key in flat:
        if key in PER_RUN_KEYS:
            raise _err(f"{where}.base.{key}", f"not allowed ({PER_RUN_KEYS[key]})")
    if reduced is not None:
        flat["run.duration_s"] = min(float(flat.get("run.duration_s", 30.0)),
                                     reduced["duration_s"])
    nested: dict[str, dict[str, Any]] = {}
    for key, v in flat.items():
        sec, _, k = key.partition(".")
        nested.setdefault(sec, {})[k] = v
    try:
        base = merge(defaults(STUDY_PROFILE), nested)
    except ConfigError as exc:
        raise ConfigError(f"{where}.base.{exc}") from None
    dims = [_parse_dim(f'{where}.dims."{key}"', key, vals, base)
            for key, vals in flatten_keys(dims_raw).items()]
    if reduced is not None:
        m = reduced["max_values"]
        dims = [Dim(d.key, d.section, d.name, d.index, d.scale,
                    d.values if len(d.values) <= m else
                    (d.values[:1] + d.values[len(d.values) - (m - 1):] if m > 1
                     else d.values[:1])) for d in dims]
        if starts is not None:
            starts = {**starts, "n_runs": min(starts["n_runs"], reduced["n_runs"])}
    n_points = math.prod(len(d.values) for d in dims)
    n_runs = n_points * len(cases) * (1 + (starts["n_runs"] if starts else 0))
    if n_runs > MAX_RUNS:
        sizes = " x ".join(str(len(d.values)) for d in dims) or "1"
        raise _err(f"{where}.dims", f"{sizes} grid points x {len(cases)} cases x "
                   f"{1 + (starts['n_runs'] if starts else 0)} starts = {n_runs} runs "
                   f"(allowed: at most {MAX_RUNS} runs per study, as a sweep's)")
    part = Part(name, kind, tuple(cases), tuple(requires), traces, base, tuple(dims), starts,
                desc)
    for point in part.points():
        try:
            part.config_at(point)
        except ConfigError as exc:
            raise ConfigError(f"{where}.dims: point {point} is inconsistent ({exc})") from None
    return part


def load_study(path_or_dict: str | Path | Mapping[str, Any], reduced: bool = False,
               origin: Path | None = None) -> Study:
    """Read and validate a study file (or an equivalent nested dict, its paths resolved
    against ``origin``, the file it came from, without checking the template exists);
    ``reduced``: apply its ``[reduced]`` table. Raises :class:`ConfigError` naming the
    offending key."""
    path: Path | None = None
    if isinstance(path_or_dict, Mapping):
        raw = copy.deepcopy(dict(path_or_dict))
        path = origin
    else:
        path = Path(path_or_dict)
        if not path.is_file():
            raise _err("study", f"no such file {str(path)!r}")
        raw = read_toml(path, "study")  # not UTF-8, not TOML, too large: one line
    for k in raw:
        if k not in TABLES:
            raise _err(k, f"unknown table (allowed: {', '.join(TABLES)})")
    st = raw.get("study")
    if not isinstance(st, Mapping):
        raise _err("study", "missing table [study] (keys: " + ", ".join(STUDY_KEYS) + ")")
    for k in st:
        if k not in STUDY_KEYS:
            raise _err(f"study.{k}", f"unknown key (allowed: {', '.join(STUDY_KEYS)})")
    name = st.get("name")
    if not isinstance(name, str) or not _NAME_RE.match(name):
        raise _err("study.name", f"expected a name [A-Za-z0-9_.-]+, got {name!r}")
    ratio = st.get("success_nu_ratio", 0.01)
    if isinstance(ratio, bool) or not isinstance(ratio, (int, float)) or not 0 < ratio < 1:
        raise _err("study.success_nu_ratio", f"expected 0 < x < 1, got {ratio!r}")
    red_raw = raw.get("reduced", {})
    if not isinstance(red_raw, Mapping):
        raise _err("reduced", f"expected a table, got {red_raw!r}")
    red = dict(REDUCED_KEYS)
    for k, v in red_raw.items():
        if k not in REDUCED_KEYS:
            raise _err(f"reduced.{k}", f"unknown key (allowed: {', '.join(REDUCED_KEYS)})")
        if isinstance(v, bool) or not isinstance(v, (int, float)) or v <= 0 or (
                k != "duration_s" and not isinstance(v, int)):
            raise _err(f"reduced.{k}", f"expected a number > 0 (an integer for {k}), "
                       f"got {v!r}")
        red[k] = v
    parts_raw = raw.get("part", [])
    if not isinstance(parts_raw, list) or not parts_raw:
        raise _err("part", "expected one or more [[part]] tables")
    names: set[str] = set()
    parts = []
    total = 0
    for i, pr in enumerate(parts_raw):
        p = _parse_part(i, pr, names, red if reduced else None)
        names.add(p.name)
        parts.append(p)
        total += len(p.points()) * len(p.cases) * (
            1 + (p.starts["n_runs"] if p.starts else 0))
        if total > MAX_RUNS:
            raise _err("part", f"the parts up to {p.name!r} make {total} runs (allowed: at "
                       f"most {MAX_RUNS} runs per study, as a sweep's)")
    root = project_root(path) if path is not None else None
    folder = path.resolve().parent if path is not None else Path.cwd()

    def rel(key: str, base: Path | None) -> Path | None:
        v = _str_field(f"study.{key}", st.get(key))
        if not v:
            return None
        p = Path(v)
        if p.is_absolute():
            return p
        return None if base is None else base / p

    template = rel("template", folder)
    if template is not None and not isinstance(path_or_dict, Mapping) \
            and not template.is_file():
        raise _err("study.template", f"no such file {str(template)!r}")
    spec = {k: raw[k] for k in TABLES if k in raw}
    return Study(name=name, description=_str_field("study.description", st.get("description")),
                 path=path, template=template, page=rel("page", root),
                 figures=rel("figures", root), success_nu_ratio=float(ratio), reduced=reduced,
                 reduced_settings=red, parts=tuple(parts), spec=spec)
