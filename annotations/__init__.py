"""The LineMark label schema: the four line-landmark types, vehicle boxes and review states.

The schema lives in ``annotations/schema.json`` (shipped as package data, read through
:mod:`importlib.resources` so it also works from a non-editable install or a wheel). Type ids equal
:class:`linemark.landmarks.LandmarkType` and, for the three painted lines, the BEV mask class
(paper §3.1 and Fig. 9: lines are labelled pixel-wise in the BEV).

    >>> schema = load_schema()
    >>> [t.name for t in schema.line_types]
    ['parking', 'lane', 'median', 'vehicle_boundary']
    >>> schema.by_id(1).mask_class
    1
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from linemark.errors import ConfigError

SCHEMA_FORMAT = "linemark.label_schema"
SCHEMA_VERSION = 1
REVIEW_STATES_REQUIRED = ("unlabelled", "labelled", "accepted", "rejected")


class SchemaError(ConfigError):
    """The label schema file is malformed (duplicate id, bad colour, missing field)."""


@dataclass(frozen=True)
class AttributeSpec:
    """One categorical attribute (e.g. ``style``: solid/dashed) with its allowed values and default."""

    name: str
    values: tuple[Any, ...]
    default: Any


@dataclass(frozen=True)
class LineTypeSpec:
    """One line-landmark type. ``color`` is RGB 0..255; ``default_width_m`` the painted width in metres.

    ``mask_class`` is the BEV mask class id (``None`` for the virtual vehicle-boundary line, which is
    derived from vehicle boxes and not rasterised into the mask).
    """

    id: int
    name: str
    label: str
    hotkey: str
    mask_class: int | None
    color: tuple[int, int, int]
    default_width_m: float
    attributes: tuple[AttributeSpec, ...]

    def default_attributes(self) -> dict[str, Any]:
        return {a.name: a.default for a in self.attributes}

    def attribute(self, name: str) -> AttributeSpec | None:
        return next((a for a in self.attributes if a.name == name), None)


@dataclass(frozen=True)
class VehicleSpec:
    name: str
    coco_category_id: int
    color: tuple[int, int, int]
    attributes: tuple[AttributeSpec, ...]

    def default_attributes(self) -> dict[str, Any]:
        return {a.name: a.default for a in self.attributes}


@dataclass(frozen=True)
class LabelSchema:
    """The parsed schema. ``line_types`` are ordered by id."""

    name: str
    line_types: tuple[LineTypeSpec, ...]
    vehicle: VehicleSpec
    review_states: tuple[str, ...]
    source: str = "schema.json"

    def by_id(self, type_id: int) -> LineTypeSpec:
        for t in self.line_types:
            if t.id == int(type_id):
                return t
        raise SchemaError(f"{self.source}: no line type with id {type_id}")

    def by_name(self, name: str) -> LineTypeSpec:
        for t in self.line_types:
            if t.name == name:
                return t
        raise SchemaError(f"{self.source}: no line type named '{name}'")

    @property
    def mask_colors(self) -> dict[int, tuple[int, int, int]]:
        """mask class id -> RGB colour (painted types only)."""
        return {t.mask_class: t.color for t in self.line_types if t.mask_class is not None}

    def validate_attributes(self, type_id: int, attrs: dict[str, Any], where: str,
                            fill_defaults: bool = True) -> dict[str, Any]:
        """Check values (and fill defaults); raises :class:`SchemaError` naming ``where`` and the field."""
        spec = self.by_id(type_id)
        out = spec.default_attributes() if fill_defaults else {}
        for k, v in (attrs or {}).items():
            a = spec.attribute(k)
            if a is None:
                raise SchemaError(f"{where}: field 'attributes.{k}' is not an attribute of type '{spec.name}'")
            if v not in a.values:
                raise SchemaError(f"{where}: field 'attributes.{k}' = {v!r} is not one of {list(a.values)}")
            out[k] = v
        return out


def _fail(source: str, msg: str) -> SchemaError:
    return SchemaError(f"{source}: {msg}")


def _color(v: Any, source: str, where: str) -> tuple[int, int, int]:
    if not (isinstance(v, list) and len(v) == 3 and all(isinstance(c, int) and 0 <= c <= 255 for c in v)):
        raise _fail(source, f"field '{where}' must be [r, g, b] with integers 0..255, got {v!r}")
    return (int(v[0]), int(v[1]), int(v[2]))


def _attributes(d: Any, source: str, where: str) -> tuple[AttributeSpec, ...]:
    if d is None:
        return ()
    if not isinstance(d, dict):
        raise _fail(source, f"field '{where}' must be an object")
    out = []
    for name, spec in d.items():
        if not isinstance(spec, dict) or not isinstance(spec.get("values"), list) or not spec["values"]:
            raise _fail(source, f"field '{where}.{name}.values' must be a non-empty list")
        default = spec.get("default", spec["values"][0])
        if default not in spec["values"]:
            raise _fail(source, f"field '{where}.{name}.default' = {default!r} is not one of its values")
        out.append(AttributeSpec(str(name), tuple(spec["values"]), default))
    return tuple(out)


def parse_schema(d: Any, source: str = "schema.json") -> LabelSchema:
    """Validate a schema dict and build a :class:`LabelSchema`; raises :class:`SchemaError`."""
    if not isinstance(d, dict) or d.get("format") != SCHEMA_FORMAT:
        raise _fail(source, f"field 'format' must be '{SCHEMA_FORMAT}'")
    if d.get("version") != SCHEMA_VERSION:
        raise _fail(source, f"field 'version' is {d.get('version')!r}, this LineMark reads {SCHEMA_VERSION}")
    raw_types = d.get("line_types")
    if not isinstance(raw_types, list) or not raw_types:
        raise _fail(source, "field 'line_types' must be a non-empty list")
    types: list[LineTypeSpec] = []
    seen_ids: set[int] = set()
    seen_names: set[str] = set()
    seen_keys: set[str] = set()
    seen_mask: set[int] = set()
    for i, t in enumerate(raw_types):
        where = f"line_types[{i}]"
        if not isinstance(t, dict):
            raise _fail(source, f"field '{where}' must be an object")
        for key in ("id", "name", "color", "default_width_m"):
            if key not in t:
                raise _fail(source, f"field '{where}.{key}' is missing")
        tid = t["id"]
        if not isinstance(tid, int) or isinstance(tid, bool) or tid < 1:
            raise _fail(source, f"field '{where}.id' must be a positive integer, got {tid!r}")
        if tid in seen_ids:
            raise _fail(source, f"field '{where}.id' duplicates id {tid}")
        name = t["name"]
        if not isinstance(name, str) or not name:
            raise _fail(source, f"field '{where}.name' must be a non-empty string")
        if name in seen_names:
            raise _fail(source, f"field '{where}.name' duplicates name '{name}'")
        hotkey = str(t.get("hotkey", str(tid)))
        if hotkey in seen_keys:
            raise _fail(source, f"field '{where}.hotkey' duplicates hotkey '{hotkey}'")
        mc = t.get("mask_class")
        if mc is not None:
            if not isinstance(mc, int) or isinstance(mc, bool) or not 1 <= mc <= 255:
                raise _fail(source, f"field '{where}.mask_class' must be null or an integer 1..255, got {mc!r}")
            if mc in seen_mask:
                raise _fail(source, f"field '{where}.mask_class' duplicates mask class {mc}")
            seen_mask.add(mc)
        w = t["default_width_m"]
        if not isinstance(w, (int, float)) or isinstance(w, bool) or not 0 < w < 5:
            raise _fail(source, f"field '{where}.default_width_m' must be a width in metres in (0, 5), got {w!r}")
        seen_ids.add(tid)
        seen_names.add(name)
        seen_keys.add(hotkey)
        types.append(LineTypeSpec(
            id=tid, name=name, label=str(t.get("label", name)), hotkey=hotkey, mask_class=mc,
            color=_color(t["color"], source, f"{where}.color"), default_width_m=float(w),
            attributes=_attributes(t.get("attributes"), source, f"{where}.attributes"),
        ))
    v = d.get("vehicle")
    if not isinstance(v, dict):
        raise _fail(source, "field 'vehicle' must be an object")
    vehicle = VehicleSpec(
        name=str(v.get("name", "vehicle")), coco_category_id=int(v.get("coco_category_id", 1)),
        color=_color(v.get("color"), source, "vehicle.color"),
        attributes=_attributes(v.get("attributes"), source, "vehicle.attributes"),
    )
    states = d.get("review_states")
    if not isinstance(states, list) or any(s not in states for s in REVIEW_STATES_REQUIRED):
        raise _fail(source, f"field 'review_states' must list {list(REVIEW_STATES_REQUIRED)}")
    if len(set(states)) != len(states):
        raise _fail(source, "field 'review_states' has a duplicate entry")
    return LabelSchema(name=str(d.get("name", "schema")), line_types=tuple(sorted(types, key=lambda s: s.id)),
                       vehicle=vehicle, review_states=tuple(states), source=source)


def load_schema(path: str | os.PathLike | None = None) -> LabelSchema:
    """Load and validate a schema file; ``None`` reads the packaged ``annotations/schema.json``."""
    if path is None:
        source = "annotations/schema.json"
        text = resources.files(__name__).joinpath("schema.json").read_text(encoding="utf-8")
    else:
        p = Path(path)
        source = str(p)
        try:
            text = p.read_text(encoding="utf-8")
        except FileNotFoundError:
            raise SchemaError(f"{source}: file not found") from None
    try:
        d = json.loads(text)
    except json.JSONDecodeError as exc:
        raise SchemaError(f"{source}: not valid JSON ({exc.msg} at line {exc.lineno})") from None
    return parse_schema(d, source=source)


__all__ = ["AttributeSpec", "LabelSchema", "LineTypeSpec", "SchemaError", "VehicleSpec", "load_schema", "parse_schema"]
