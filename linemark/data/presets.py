"""Seeded configurations of the synthetic world (``linemark generate --preset``).

A preset is a :class:`SynthConfig`: one frozen value that fixes the lot layout statistics, the ego
route, the lighting and the camera effects. Together with the seed it determines every byte written
(same seed, same preset, same size -> same files). See ``docs/synthetic_world.md``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace

from linemark.errors import ConfigError

ROUTES = ("aisles", "perpendicular", "turns", "end_aisle")
"""The ego routes of :mod:`linemark.data.trajectory` (``SynthConfig.route``)."""


@dataclass(frozen=True)
class SynthConfig:
    """Everything the generator varies, with defaults of the ``default`` preset.

    Layout: ``slot_weights`` (perpendicular, angled, parallel) chooses each row's slot kind;
    ``occupancy`` is the fraction of slots holding a parked car; ``num_moving`` cars drive along
    the aisles. Paint: ``wear`` fades paint (0 new .. 1 nearly gone), ``gap_rate_per_m`` breaks it.
    Route: ``route`` is 'aisles' (along the lanes, turning into the next aisle), 'turns' (the same drive,
    starting at speed a few metres before an aisle's end: short clips turn), 'end_aisle' (that drive joined at
    the end of its turn: short clips drive along the turning aisle past the rows' ends) or 'perpendicular' (across the
    aisles, so the lines pass under the car at right angles, the paper's Fig. 12a).
    Look: ``lighting`` is 'day' (bright fluorescent), 'dim' or 'night' (few lights on, spot pools,
    headlights); ``noise_sigma`` (8-bit units at 1280x960), ``blur_px`` (Gaussian sigma at 1280x960),
    ``exposure_jitter`` (log2 stops) and ``wb_jitter`` (per-channel gain spread).
    """

    name: str = "default"
    description: str = "mixed slots, light traffic, bright garage lighting, ego follows the aisles"
    slot_weights: tuple[float, float, float] = (0.6, 0.25, 0.15)
    occupancy: float = 0.65
    num_moving: int = 2
    wear: float = 0.15
    gap_rate_per_m: float = 0.0
    yellow_parking: float = 0.25
    route: str = "aisles"
    speed_mps: float = 3.0
    stop_probability: float = 0.5
    lighting: str = "day"
    noise_sigma: float = 2.0
    blur_px: float = 0.6
    exposure_jitter: float = 0.25
    wb_jitter: float = 0.05
    fps: float = 10.0
    lines_through_cross_aisle: bool = False
    num_aisles: int = 3

    def __post_init__(self) -> None:
        if self.route not in ROUTES:
            raise ConfigError(f"preset {self.name!r}: field 'route' is {self.route!r}, expected one of {', '.join(ROUTES)}")

    def to_dict(self) -> dict:
        return asdict(self)


PRESETS: dict[str, SynthConfig] = {
    "default": SynthConfig(),
    "night": SynthConfig(
        name="night", description="dark garage: most ceiling lights off, spot-light pools, headlights, more noise",
        lighting="night", noise_sigma=5.0, blur_px=0.8, exposure_jitter=0.15),
    "occluded": SynthConfig(
        name="occluded", description="dense traffic: nearly every slot taken and six moving cars",
        occupancy=0.95, num_moving=6, slot_weights=(0.7, 0.2, 0.1)),
    "perpendicular": SynthConfig(
        name="perpendicular", description="ego drives across the aisles: lines pass at right angles (Fig. 12a)",
        route="perpendicular", lines_through_cross_aisle=True, speed_mps=2.5, stop_probability=0.2),
    "worn": SynthConfig(
        name="worn", description="old garage: faded and broken paint, dim light, stains",
        wear=0.6, gap_rate_per_m=0.12, lighting="dim", noise_sigma=3.0),
    "yellow": SynthConfig(
        name="yellow", description="yellow slot lines in most lots and more angled rows (the lots the default "
        "test set finds hardest; a training mix, session 18)",
        yellow_parking=0.85, slot_weights=(0.4, 0.45, 0.15)),
    "turns": SynthConfig(
        name="turns", description="the default lots, each clip starting at speed a few metres before the end of "
        "an aisle: short clips turn into the next (the lines cross the BEV at every angle; a training mix, "
        "session 25)", route="turns", stop_probability=0.0),
}
# the yellow lots on the turns route: yellow slot lines seen at every angle next to the yellow median
PRESETS["yellow_turns"] = replace(
    PRESETS["yellow"], name="yellow_turns", description="the yellow lots on the turns route: yellow slot lines seen "
    "at every angle next to the yellow median (a training mix, session 25)", route="turns", stop_probability=0.0)
# the end of that turn: along the turning aisle past the rows' ends, in the default and the yellow lots
PRESETS["end_aisle"] = replace(
    PRESETS["turns"], name="end_aisle", description="the default lots, each clip joining the turns drive at the end "
    "of its turn: along the turning aisle, past the rows' ends, whose entrance lines cross the ego's path in short "
    "pieces (a training mix, session 26)", route="end_aisle")
PRESETS["yellow_end_aisle"] = replace(
    PRESETS["yellow_turns"], name="yellow_end_aisle", description="the yellow lots on the end_aisle route: yellow "
    "and angled rows seen end-on (a training mix, session 26)", route="end_aisle")


def get_preset(name: str, **overrides) -> SynthConfig:
    """The preset ``name`` (ConfigError listing the known ones otherwise), optionally with overrides."""
    if name not in PRESETS:
        raise ConfigError(f"preset: field 'preset' is {name!r}, expected one of {', '.join(PRESETS)}")
    return replace(PRESETS[name], **overrides) if overrides else PRESETS[name]
