"""The configuration reference, generated from :data:`vsasfm.sim.config.SCHEMA`.

One generator, two outputs: ``vsasfm config --list`` prints it (plain text, or Markdown with
``--markdown``) and the documentation site builds its *Configuration reference* page from it
at build time (``docs/hooks/reference.py``), so the page cannot drift from the schema.

Every key gets its type, default, unit, allowed values and description. The unit is the
key's own (``Key.unit``) when set, else read from its name's suffix (``_s``, ``_ms``,
``_hz``, ``_m``, ``_deg``, ``_px``, ``_mps``), else from a unit in parentheses in its doc
string (``"focal length (px)"``); ``-`` when it has none.
"""

from __future__ import annotations

import re
from typing import Any

from .config import SCHEMA, Key, _toml_value, defaults
from .profiles import DEFAULT_PROFILE, PROFILES

#: Units read from a key's name suffix.
SUFFIX_UNITS = {"_mps": "m/s", "_ms": "ms", "_hz": "Hz", "_deg": "deg", "_px": "px",
                "_s": "s", "_m": "m"}
#: Units recognized in parentheses in a doc string.
DOC_UNITS = ("s", "ms", "Hz", "m", "px", "deg", "rad", "1/s", "1/m", "m/s", "m, rad",
             "0-255 scale")

_SECTION_DOC = {
    "run": "what is simulated and at which rates",
    "robot": "the robot carrying the camera and its plant",
    "scene": "the target, the desired and the initial pose, the depth prior",
    "sensing": "the camera: intrinsics, rate, noise, latency, image rendering",
    "gains": "the controller's gains and thresholds ([P] Sec. III-IV)",
    "observer": "the active-SfM observer ([P] Eq. (2))",
}


def key_unit(name: str, key: Key) -> str:
    """The unit of a key (see the module docstring); ``""`` when it has none."""
    unit = getattr(key, "unit", "")
    if unit:
        return str(unit)
    for suf, u in SUFFIX_UNITS.items():
        if name.endswith(suf):
            return u
    found = [m for m in re.findall(r"\(([^()]*)\)", key.doc) if m in DOC_UNITS]
    return ", ".join(dict.fromkeys(found))


def _type_name(key: Key) -> str:
    if key.type is list and getattr(key, "strings", False):
        return "list of strings"
    if key.type is list:
        return "list of [x, y, z]" if key.item_length == 3 else "list of floats"
    t = key.type
    names = {float: "float", int: "int", str: "string", bool: "bool", list: "list",
             dict: "table"}
    if isinstance(t, tuple):
        return " or ".join(names.get(x, x.__name__) for x in t)
    return names.get(t, t.__name__)


def reference_rows() -> list[dict[str, Any]]:
    """One row per key: ``section, key, type, default, unit, allowed, doc`` and one
    default per profile (``default_robust``, ``default_paper``; ``default``: the default
    profile's)."""
    per = {p: defaults(p) for p in PROFILES}
    rows = []
    for sec, keys in SCHEMA.items():
        for name, key in keys.items():
            row = {"section": sec, "key": name, "type": _type_name(key),
                   "default": _toml_value(per[DEFAULT_PROFILE][sec][name]),
                   "unit": key_unit(name, key) or "-",
                   "allowed": key.allowed or "any", "doc": key.doc}
            for p in PROFILES:
                row[f"default_{p}"] = _toml_value(per[p][sec][name])
            rows.append(row)
    return rows


def _md_cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def reference_markdown() -> str:
    """The reference as a Markdown page (the documentation site's)."""
    out = ["# Configuration reference", "",
           "Generated from the schema (`vsasfm.sim.config.SCHEMA`) when the site is built; "
           "`vsasfm config --list` prints the same reference. A configuration file is TOML "
           "with these sections; any key can be overridden with `--set section.key=value` "
           "(the value in TOML syntax, a bare word is a string). An unknown key, a wrong "
           "type or a value outside the allowed ones is an error naming the key and what "
           "is allowed (exit code 2), before anything runs. Two columns of defaults: "
           "`run.profile = \"robust\"` (the default of `vsasfm run`, `sweep`, `record` "
           "and `ServoLoop`) and `\"paper\"` (`vsasfm paper`, [P]'s strategy as printed; "
           "`vsasfm.sim.profiles`).", ""]
    rows = reference_rows()
    for sec in SCHEMA:
        out += [f"## `[{sec}]`", ""]
        if sec in _SECTION_DOC:
            out += [_SECTION_DOC[sec].capitalize() + ".", ""]
        heads = " | ".join(f"default ({p})" for p in PROFILES)
        out += [f"| key | type | {heads} | unit | allowed | description |",
                "|---|---|" + "---|" * len(PROFILES) + "---|---|---|"]
        for r in rows:
            if r["section"] == sec:
                dflt = " | ".join(f"`{_md_cell(r[f'default_{p}'])}`" for p in PROFILES)
                out.append(f"| `{sec}.{r['key']}` | {r['type']} | {dflt} "
                           f"| {r['unit']} | {_md_cell(r['allowed'])} | {_md_cell(r['doc'])} |")
        out.append("")
    return "\n".join(out)


def reference_text() -> str:
    """The reference as plain text (``vsasfm config --list``): one key per block."""
    out = []
    for r in reference_rows():
        dflt = ", ".join(f"default ({p}) {r[f'default_{p}']}" for p in PROFILES)
        out.append(f"{r['section']}.{r['key']}  ({r['type']}, {dflt}, "
                   f"unit {r['unit']}, allowed: {r['allowed']})")
        out.append(f"    {r['doc']}")
    return "\n".join(out) + "\n"


__all__ = ["key_unit", "reference_markdown", "reference_rows", "reference_text"]
