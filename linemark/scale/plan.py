"""Sequence plans: the list of synthetic sequences a measurement needs, as one TOML file.

The held-out and tuning sequences are not committed (gigabytes of JPEG). They are rendered from their seeds, so a
plan is enough to get them back: ``linemark generate --plan heldout runs/heldout1280`` renders every sequence
of the plan into ``runs/heldout1280/<name>``. A sequence that is already there, complete and the same
(preset, seed, frames, sizes and generator code: the folder's identity, :mod:`linemark.data.sequence_writer`)
is skipped.

A plan file::

    description = "what the sequences are for"

    [defaults]            # optional: any field of a sequence but its name
    frames = 400
    size = "1280x960"     # camera image size WxH
    bev = "600x480"       # optional: GT mask size HxW (default: the default BEV)

    [[sequence]]
    name = "default"      # folder name under the output root
    preset = "default"
    seed = 950000

The built-in plans are in ``linemark/data/plans`` (:func:`builtin_plans`; this loader lives in ``linemark.scale`` so
that editing it does not change the generator code hash of ``linemark/data/*.py``); ``--plan`` takes one of their names
or the path of a file of one's own. Every field is checked on loading: a bad one is a :class:`ConfigError`
that names the file and the field (``heldout.toml: sequence[2].seed: ...``).
"""

from __future__ import annotations

import re
import tomllib
from dataclasses import dataclass
from pathlib import Path

from linemark.errors import ConfigError

PLANS_DIR = Path(__file__).resolve().parent.parent / "data" / "plans"   # (TOML, outside the generator code hash)

_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")
_FIELDS = {"name", "preset", "seed", "frames", "size", "bev"}


@dataclass(frozen=True)
class PlannedSequence:
    """One sequence of a plan: rendered into ``<root>/<name>``. ``image_size`` (W, H) px of each camera image;
    ``bev_shape`` (H, W) px of the GT masks, None for the default BEV."""

    name: str
    preset: str
    seed: int
    frames: int
    image_size: tuple[int, int]
    bev_shape: tuple[int, int] | None = None


@dataclass(frozen=True)
class SequencePlan:
    """A loaded plan: where it came from (``source``, for messages), what it is for, and its sequences (names
    distinct, in file order)."""

    source: str
    description: str
    sequences: tuple[PlannedSequence, ...]


def builtin_plans() -> dict[str, Path]:
    """Name -> file of the plans shipped with LineMark (``heldout``, ``tuning``)."""
    return {p.stem: p for p in sorted(PLANS_DIR.glob("*.toml"))}


def resolve_plan(name_or_path: str) -> Path:
    """A built-in plan's name or a file's path -> the file; ConfigError when it is neither."""
    plans = builtin_plans()
    if name_or_path in plans:
        return plans[name_or_path]
    p = Path(name_or_path)
    if p.is_file():
        return p
    raise ConfigError(f"--plan: {name_or_path!r} is neither a file nor a built-in plan "
                      f"(built-in: {', '.join(plans) or 'none'})")


def load_plan(name_or_path: str) -> SequencePlan:
    """Read and check a plan (a built-in name or a path) -> :class:`SequencePlan`."""
    path = resolve_plan(name_or_path)
    where = path.name if path.parent == PLANS_DIR else str(path)
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise ConfigError(f"{where}: not a valid TOML file ({e})") from None
    except OSError as e:
        raise ConfigError(f"{where}: cannot be read ({e.strerror})") from None
    return parse_plan(doc, where)


def parse_plan(doc: dict, where: str) -> SequencePlan:
    """A plan's parsed TOML ``doc`` -> :class:`SequencePlan`; ``where`` names the file in errors."""
    from linemark.data.presets import PRESETS

    unknown = set(doc) - {"description", "defaults", "sequence"}
    if unknown:
        raise ConfigError(f"{where}: unknown top-level field {sorted(unknown)[0]!r} "
                          "(expected description, defaults, sequence)")
    description = doc.get("description", "")
    if not isinstance(description, str):
        raise ConfigError(f"{where}: description: expected a string, got {description!r}")
    defaults = doc.get("defaults", {})
    if not isinstance(defaults, dict):
        raise ConfigError(f"{where}: defaults: expected a table, got {defaults!r}")
    bad = set(defaults) - (_FIELDS - {"name"})
    if bad:
        raise ConfigError(f"{where}: defaults.{sorted(bad)[0]}: unknown field "
                          f"(expected {', '.join(sorted(_FIELDS - {'name'}))})")
    entries = doc.get("sequence")
    if not isinstance(entries, list) or not entries:
        raise ConfigError(f"{where}: sequence: expected at least one [[sequence]] table")
    out: list[PlannedSequence] = []
    seen: set[str] = set()
    for i, entry in enumerate(entries):
        at = f"{where}: sequence[{i}]"
        if not isinstance(entry, dict):
            raise ConfigError(f"{at}: expected a table, got {entry!r}")
        bad = set(entry) - _FIELDS
        if bad:
            raise ConfigError(f"{at}.{sorted(bad)[0]}: unknown field (expected {', '.join(sorted(_FIELDS))})")
        f = {**defaults, **entry}
        for key in ("name", "preset", "seed", "frames", "size"):
            if key not in f:
                raise ConfigError(f"{at}.{key}: missing (give it in the sequence or in [defaults])")
        name = f["name"]
        if not isinstance(name, str) or not _NAME.match(name):
            raise ConfigError(f"{at}.name: expected a folder name of letters, digits, '_', '-' or '.', got {name!r}")
        if name in seen:
            raise ConfigError(f"{at}.name: {name!r} appears twice")
        seen.add(name)
        if f["preset"] not in PRESETS:
            raise ConfigError(f"{at}.preset: unknown preset {f['preset']!r} (one of {', '.join(PRESETS)})")
        for key, lo in (("seed", 0), ("frames", 1)):
            v = f[key]
            if isinstance(v, bool) or not isinstance(v, int) or v < lo:
                raise ConfigError(f"{at}.{key}: expected an integer >= {lo}, got {v!r}")
        size = _pair(f["size"], f"{at}.size", "WIDTHxHEIGHT such as 1280x960")
        bev = _pair(f["bev"], f"{at}.bev", "HEIGHTxWIDTH such as 600x480") if "bev" in f else None
        out.append(PlannedSequence(name, f["preset"], f["seed"], f["frames"], size, bev))
    return SequencePlan(where, description, tuple(out))


def _pair(text, at: str, what: str) -> tuple[int, int]:
    """'AxB' -> (A, B), both positive; ConfigError naming the field otherwise."""
    m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", text) if isinstance(text, str) else None
    if m is None or int(m.group(1)) <= 0 or int(m.group(2)) <= 0:
        raise ConfigError(f"{at}: expected {what}, got {text!r}")
    return int(m.group(1)), int(m.group(2))
