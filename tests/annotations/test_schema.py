from __future__ import annotations

import json
from importlib import resources

import pytest

from annotations import SchemaError, load_schema, parse_schema
from linemark.errors import LineMarkError
from linemark.landmarks import LandmarkType, MaskClass


def _raw() -> dict:
    return json.loads(resources.files("annotations").joinpath("schema.json").read_text())


def test_packaged_schema_has_the_four_types_matching_landmarks():
    s = load_schema()
    assert [t.id for t in s.line_types] == [int(t) for t in LandmarkType]
    assert [t.name for t in s.line_types] == [t.slug for t in LandmarkType]
    for t in s.line_types:
        lt = LandmarkType(t.id)
        assert t.mask_class == (None if lt.mask_class is None else int(lt.mask_class))
        assert 0 < t.default_width_m < 1
    assert set(s.mask_colors) == {int(MaskClass.PARKING), int(MaskClass.LANE), int(MaskClass.MEDIAN)}
    assert s.by_name("lane").attribute("style").values == ("solid", "dashed")
    assert "rejected" in s.review_states


def test_duplicate_id_is_rejected_with_field():
    d = _raw()
    d["line_types"][1]["id"] = 1
    with pytest.raises(SchemaError, match=r"line_types\[1\]\.id' duplicates id 1"):
        parse_schema(d, "bad.json")
    assert issubclass(SchemaError, LineMarkError)


@pytest.mark.parametrize("mutate, field", [
    (lambda d: d["line_types"][0].__setitem__("color", [300, 0, 0]), "line_types[0].color"),
    (lambda d: d["line_types"][2].__setitem__("mask_class", 1), "line_types[2].mask_class"),
    (lambda d: d["line_types"][0].__setitem__("default_width_m", -1), "line_types[0].default_width_m"),
    (lambda d: d["line_types"][0]["attributes"]["style"].__setitem__("default", "wavy"), "attributes.style.default"),
    (lambda d: d.__setitem__("version", 9), "version"),
    (lambda d: d["line_types"][3].pop("name"), "line_types[3].name"),
])
def test_bad_fields_are_named(mutate, field):
    d = _raw()
    mutate(d)
    with pytest.raises(SchemaError) as ei:
        parse_schema(d, "s.json")
    assert field in str(ei.value) and str(ei.value).startswith("s.json")


def test_load_from_file_and_invalid_json(tmp_path):
    p = tmp_path / "schema.json"
    p.write_text(json.dumps(_raw()))
    assert load_schema(p).by_id(3).name == "median"
    p.write_text("{ nope")
    with pytest.raises(SchemaError, match="not valid JSON"):
        load_schema(p)


def test_attribute_validation():
    s = load_schema()
    assert s.validate_attributes(1, {"style": "dashed"}, "x")["style"] == "dashed"
    with pytest.raises(SchemaError, match="attributes.style"):
        s.validate_attributes(1, {"style": "wavy"}, "x")
