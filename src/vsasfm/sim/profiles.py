"""Profiles: which strategy a configuration gets where it leaves a key at its default.

Two profiles, one declared table (:data:`PROFILES`), read by
:func:`vsasfm.sim.config.defaults` and :func:`vsasfm.sim.config.merge`:

- ``"robust"`` (the default of ``vsasfm run``, ``sweep``, ``record`` and
  :class:`vsasfm.loop.ServoLoop`): the strategy that converges best from wide starts, the
  estimation-aware switch (``switching.estimation_aware``, docs/near_goal.md) with a
  visibility margin for its gathering circle (``switching.visibility_margin_px``) and its
  gathering phase only where law (10)'s own motion excites the observer less
  (``switching.explore_rate_fraction``), hard joint limits (law (9) under the joint limits,
  ``control.limits = "qp"``, docs/joint_limits.md), the gains of (9) and (10) critically
  damped at 0.5 rad/s instead of [P]'s 0.4 (``gains.k_p``, ``gains.k_v``),
  on top of what every profile has: the joint-limit avoidance in the null space of (10)
  and the singularity guard of (10). Measured: docs/robust.md.
- ``"paper"`` (``vsasfm paper`` and the findings study): the strategy of [P] as printed,
  the switching of Sec. III-C and law (9) scaled into the limits; the guard and the
  avoidance stay on, as before profiles existed: neither acts on the paper's runs
  (docs/near_goal.md), so ``vsasfm paper``'s outputs are unchanged bit for bit.

The schema (:data:`vsasfm.sim.config.SCHEMA`) holds the paper profile's values; a profile
is the set of keys it sets differently. A configuration records its profile
(``run.profile``) beside every value it resolved to, so each output says which it ran.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

#: The profile of a configuration that does not name one.
DEFAULT_PROFILE = "robust"

#: profile -> {(section, key): value}: where a profile differs from the schema's values.
PROFILES: dict[str, dict[tuple[str, str], Any]] = {
    "robust": {
        ("switching", "estimation_aware"): True,
        ("control", "limits"): "qp",
        # the gathering circle slows within 30 px of the border and stops within 15 px:
        # the three starts around the goal that the switch alone lost out of the image
        # within 1.1 s (a point a few pixels from the border) converge (docs/robust.md)
        ("switching", "visibility_margin_px"): 15.0,
        # a start from farther than switching.explore_nu enters the gathering phase only
        # while law (10)'s own motion excites the observer at less than half the circle's
        # rate: otherwise the circle interrupted (10)'s active motion and those starts of
        # the wide domain converged later than with the paper's profile (docs/robust.md)
        ("switching", "explore_rate_fraction"): 0.5,
        # law (9)/(10)'s gains critically damped at 0.5 rad/s instead of [P]'s 0.4: the
        # hard limits (the QP) and the switch keep every start of the sweeps in the image
        # and inside the joint limits (docs/robust.md)
        ("gains", "k_p"): 0.25,
        ("gains", "k_v"): 1.0,
    },
    "paper": {},
}

#: One line per profile (``vsasfm config --list``, the key's documentation).
PROFILE_DOCS = {
    "robust": "the strategy that converges best from wide starts: the estimation-aware "
              "switch (with a visibility margin), hard joint limits (the QP of law (9)) "
              "and the gains at 0.5 rad/s; docs/robust.md",
    "paper": "[P]'s strategy as printed (vsasfm paper, the findings study)",
}


def profile_value(profile: str, sec: str, key: str, schema_default: Any) -> Any:
    """The default of ``sec.key`` under ``profile``."""
    return PROFILES[profile].get((sec, key), schema_default)


def apply_profile(cfg: dict[str, dict[str, Any]], profile: str) -> None:
    """Set the keys of ``profile``'s table in the complete configuration ``cfg``."""
    for (sec, key), v in PROFILES[profile].items():
        cfg[sec][key] = v


def rebase(out: dict[str, dict[str, Any]], old: str, new: str,
           update: Mapping[str, Any], schema_defaults: Mapping[str, Mapping[str, Any]]) -> None:
    """After a merge that changed ``run.profile`` from ``old`` to ``new``: every key of
    either profile's table that ``update`` does not set and that holds ``old``'s default
    takes ``new``'s (a key set to another value stays as set)."""
    keys = set(PROFILES[old]) | set(PROFILES[new])
    for sec, key in keys:
        given = update.get(sec)
        if isinstance(given, Mapping) and key in given:
            continue
        d = schema_defaults[sec][key]
        if out[sec][key] == profile_value(old, sec, key, d):
            out[sec][key] = profile_value(new, sec, key, d)


__all__ = ["DEFAULT_PROFILE", "PROFILES", "PROFILE_DOCS", "apply_profile", "profile_value",
           "rebase"]
