"""The typed configuration sections follow the schema exactly and round-trip."""

from __future__ import annotations

import dataclasses

import pytest

from vsasfm.sim.config import _SECTIONS, SCHEMA, Config, ConfigError, load, typed


def test_sections_match_the_schema():
    assert set(_SECTIONS) == set(SCHEMA)
    for sec, cls in _SECTIONS.items():
        assert [f.name for f in dataclasses.fields(cls)] == list(SCHEMA[sec]), sec


def test_typed_round_trip_and_replace():
    cfg = load(None, ['scene.target="points"',
                      "scene.points_m=[[0.0,0.0,0.0],[0.1,0.0,0.0],[0.0,0.1,0.02]]"],
                          profile="paper")
    c = typed(cfg)
    assert isinstance(c, Config) and typed(c) is c
    assert c.scene.points_m[2] == (0.0, 0.1, 0.02)
    assert c.to_dict() == cfg
    c0 = c.replace(run={"case": "case0"})
    assert c0.run.case == "case0" and c.run.case == "case1"
    with pytest.raises(ConfigError, match="run.case"):
        c.replace(run={"case": "nope"})
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.run.case = "case2"  # type: ignore[misc]
