"""Per-target defaults: the start and the gains a primitive target gets where a
configuration leaves a key at its default.

One declared table (:data:`TARGET_DEFAULTS`), read by :func:`vsasfm.sim.config.merge`
beside the profiles' (:mod:`vsasfm.sim.profiles`): when a layer sets ``scene.target`` to a
sphere or a cylinder, every key of the target's row that the same layer does not set and
that still holds the previous target's default takes the new target's. A key set
explicitly (in that layer or an earlier one, to another value) stays as set, and the
resolved values are what every run's ``config.toml`` records. The point targets have no
row: their defaults are the schema's, so ``vsasfm paper`` on points is unchanged.

Why these values (measured, docs/features.md "Per-target defaults"):

- ``observer.alpha = 2e4`` and ``active.strategy = "normalized"`` (the sphere): law (10)
  makes ``nu`` follow (12) in the features' own units, and one unit of a sphere's
  ``s = P0 / R`` is ``R`` metres (0.1 m) where one unit of a point's ``x`` is ``Z`` (0.5 m
  at the goal): the same task moves the camera about five times slower, ``sigma^2`` drops
  by about twenty, and with the points' ``alpha = 1500`` the estimate does not settle in
  30 s. ``alpha`` sets the reference system's ``omega_n = sqrt(alpha) sigma`` for the speed
  the task produces, and the normalized active term (a push of constant magnitude
  ``k_sigma``) keeps the camera moving in the task's null space where the paper's gradient
  ``2 k_sigma v`` is cancelled by the damping of (11).
- ``scene.init_rotation_deg = [10, 10, 70]`` (the cylinder): its axis is unoriented, so the
  points' start rotated by 110 deg about the optical axis is, for its limbs, 70 deg from the
  goal the other way round; the short way (the one its task error takes) then ends with the
  gantry's joint 4 at 3.18 rad, beyond its limit (2.73). Rotated by 70 deg the start has
  the same limbs' distance to the goal and the short way leads back to the home
  configuration. The cylinder keeps the paper's gains: its chart measures the axis'
  displacement in units of its distance (``h`` over ``|h*|``), so the task moves the camera
  at the points' speeds, and ``alpha = 2e4`` with the normalized term amplifies the limbs'
  pixel noise (``chi_hat`` 1.7 % off at 30 s under camera sensing, 0.26 % with the paper's
  gains).
- ``switching.estimation_aware = false`` (both, the robust profile's ``true`` otherwise):
  on a primitive the switch can only hold phase 1 (the points' gathering law, which
  regulates the image centroid of point features, is not ported), and near the goal that
  hold keeps law (10) running at small ``nu`` without gathering more excitation: from two
  starts 5-6 cm and 10-25 deg from the goal the cylinder ended at 1.8 % and 3.1 % of
  ``nu(0)`` at 30 s with it against 0.08 % and 0.23 % without, its estimate no better (52 %
  and 122 % off both ways); from the default starts it changes nothing (8 e-folds within
  1.4 s). ``--set switching.estimation_aware=true`` turns it on.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

#: scene.target -> {(section, key): value}: where the target's defaults differ from the
#: schema's (the targets without a row: none)
TARGET_DEFAULTS: dict[str, dict[tuple[str, str], Any]] = {
    "sphere": {
        ("observer", "alpha"): 20000.0,
        ("active", "strategy"): "normalized",
        ("switching", "estimation_aware"): False,
    },
    "cylinder": {
        ("scene", "init_rotation_deg"): [10.0, 10.0, 70.0],
        ("switching", "estimation_aware"): False,
    },
}


def target_value(target: str, sec: str, key: str, default: Any) -> Any:
    """The default of ``sec.key`` for ``scene.target = target`` (``default``: the one of
    the profile in force, where the target has no value of its own)."""
    return TARGET_DEFAULTS.get(target, {}).get((sec, key), default)


def retarget(out: dict[str, dict[str, Any]], old: str, new: str, update: Mapping[str, Any],
             default_of: Callable[[str, str], Any]) -> None:
    """After a merge that changed ``scene.target`` from ``old`` to ``new``: every key of
    either target's row that ``update`` does not set and that holds ``old``'s default takes
    ``new``'s (``default_of(sec, key)``: the value without a target row, the profile's)."""
    keys = set(TARGET_DEFAULTS.get(old, {})) | set(TARGET_DEFAULTS.get(new, {}))
    for sec, key in sorted(keys):
        given = update.get(sec)
        if isinstance(given, Mapping) and key in given:
            continue
        d = default_of(sec, key)
        if out[sec][key] == target_value(old, sec, key, d):
            v = target_value(new, sec, key, d)
            out[sec][key] = list(v) if isinstance(v, list) else v


def target_held(out: Mapping[str, Mapping[str, Any]], target: str) -> dict[tuple[str, str], Any]:
    """The keys of ``target``'s row that ``out`` holds at the target's values (taken
    before a profile's rebase, given back to :func:`keep_target`)."""
    return {k: v for k, v in TARGET_DEFAULTS.get(target, {}).items()
            if out[k[0]][k[1]] == v}


def keep_target(out: dict[str, dict[str, Any]], held: Mapping[tuple[str, str], Any],
                update: Mapping[str, Any]) -> None:
    """After a profile's rebase: the keys ``held`` at the target's values that ``update``
    does not set keep them (a profile's default does not replace a target's)."""
    for (sec, key), v in held.items():
        given = update.get(sec)
        if not (isinstance(given, Mapping) and key in given):
            out[sec][key] = list(v) if isinstance(v, list) else v


__all__ = ["TARGET_DEFAULTS", "keep_target", "retarget", "target_held", "target_value"]
