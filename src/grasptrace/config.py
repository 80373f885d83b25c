"""All analysis parameters in one frozen value, loadable from TOML and written into task.json.

Each pass keeps its parameters in its own frozen dataclass (the spec's [ours] rules as named
fields with their defaults); :class:`Config` gathers them. A TOML file overrides any of them:

```toml
[segmentation]
episode_prominence = 0.2
[search]
max_penetration = 0.002
```
"""

from __future__ import annotations

import dataclasses
import math
import pathlib
import tomllib
from dataclasses import dataclass, field
from typing import Any

from grasptrace.errors import ConfigError, GrasptraceError
from grasptrace.fingers import FingersConfig
from grasptrace.profiles import ProfilesConfig
from grasptrace.registration import RegistrationConfig
from grasptrace.repetition import RepetitionConfig
from grasptrace.robot import RobotConfig
from grasptrace.search import SearchConfig
from grasptrace.segmentation import SegmentationConfig
from grasptrace.taxonomy import TaxonomyConfig

__all__ = ["LocalizationConfig", "GraspConfig", "Config", "load_config", "config_to_dict"]


@dataclass(frozen=True)
class LocalizationConfig:
    """Elevation maps and gross position (analysis.md §3.1–3.2).

    Attributes
    ----------
    table_inlier_band : float
        RANSAC inlier band of the table plane, m.
    cell : float
        Elevation-map cell, m.
    difference_threshold : float
        Height difference that marks a cell as taken or put, m.
    min_region_cells : int
        Smallest connected region kept.
    min_region_volume : float
        A smaller region is kept too when the volume it gained or lost is at least this, m³
        [ours: 2 cm³; a key standing in a holder covers a single row of cells].
    region_join_gap : float
        Changed cells this close are one region, m [ours: 1 cm; a key's top edge seen
        edge-on breaks into pieces a few cells apart].
    stack_radius : float
        Without a taken region, the height of what stands under the grasping fingertips is
        read within this horizontal distance of each, m [ours]; the object is then fitted up
        to the tallest as well (it may stand on another object).
    hand_search_radius : float
        Without a usable difference, the object is searched for within this distance of the
        hand at the grasp frame, m [ours].
    """

    table_inlier_band: float = 0.003
    cell: float = 0.003
    difference_threshold: float = 0.005
    min_region_cells: int = 20
    min_region_volume: float = 2e-6
    region_join_gap: float = 0.01
    stack_radius: float = 0.02
    hand_search_radius: float = 0.15


@dataclass(frozen=True)
class GraspConfig:
    """Pass 2 choices outside the search and the taxonomy.

    Attributes
    ----------
    contact_tolerance : float
        A segment touches the object when its surface is this close, m [paper: 1.0 cm].
    reorient : bool
        Run the re-orientation search (False measures what it buys).
    near_object_distance : float
        A grasp frame whose hand is farther than this from every object gives grasp "none", m.
    average_s : float
        Pass 2 uses the hand averaged over ± this around the grasp frame, s [ours: the hand is
        still there and glove noise is per sample; 0 uses the single frame].
    retry_unknown_radius : float
        When the contacts at the re-oriented pose fit no grasp rule (``unknown``) although
        the object moved with the hand (so it was held), the search is repeated with the cost
        radius widened to this, and its label is kept if it names a grasp, m; 0 disables
        [ours: analysis.md's 2 cm. The default 1 cm radius (see ``SearchConfig.cost_radius``)
        leaves out a digit that the tracker error put 1-2 cm off, which then stays off and
        leaves the grasp unnamed].
    """

    contact_tolerance: float = 0.01
    reorient: bool = True
    near_object_distance: float = 0.05
    average_s: float = 0.1
    retry_unknown_radius: float = 0.02

    def __post_init__(self) -> None:
        v = self.retry_unknown_radius
        if not (math.isfinite(v) and v >= 0):
            raise ConfigError(f"GraspConfig.retry_unknown_radius: expected >= 0 m, found {v!r}")


@dataclass(frozen=True)
class Config:
    """Every parameter of the analysis."""

    profiles: ProfilesConfig = field(default_factory=ProfilesConfig)
    segmentation: SegmentationConfig = field(default_factory=SegmentationConfig)
    localization: LocalizationConfig = field(default_factory=LocalizationConfig)
    registration: RegistrationConfig = field(default_factory=RegistrationConfig)
    grasp: GraspConfig = field(default_factory=GraspConfig)
    search: SearchConfig = field(default_factory=SearchConfig)
    fingers: FingersConfig = field(default_factory=FingersConfig)
    taxonomy: TaxonomyConfig = field(default_factory=TaxonomyConfig)
    repetition: RepetitionConfig = field(default_factory=RepetitionConfig)
    robot: RobotConfig = field(default_factory=RobotConfig)


def _plain(value: Any) -> Any:
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    if hasattr(value, "item"):
        return value.item()
    return value


def config_to_dict(config: Config) -> dict:
    """The configuration as plain JSON-ready data, one table per pass."""
    out = {}
    for f in dataclasses.fields(config):
        section = getattr(config, f.name)
        out[f.name] = {
            g.name: _plain(getattr(section, g.name)) for g in dataclasses.fields(section)
        }
    return out


def config_from_dict(data: dict, *, source: str = "config") -> Config:
    """A Config from nested tables; unknown sections or keys are errors."""
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: expected a table of sections")
    sections = {f.name: f for f in dataclasses.fields(Config)}
    kwargs = {}
    for name, table in data.items():
        if name not in sections:
            raise ConfigError(
                f"{source}: unknown section [{name}]; sections are {', '.join(sections)}"
            )
        default = getattr(Config(), name)
        if not isinstance(table, dict):
            raise ConfigError(f"{source}: [{name}] must be a table")
        known = {g.name: g for g in dataclasses.fields(default)}
        for key, value in table.items():
            if key not in known:
                raise ConfigError(
                    f"{source}: unknown key {name}.{key}; keys are {', '.join(known)}"
                )
            current = getattr(default, key)
            if isinstance(current, bool) != isinstance(value, bool) or (
                isinstance(current, int | float) and not isinstance(value, int | float)
            ):
                raise ConfigError(
                    f"{source}: {name}.{key} expects {type(current).__name__}, found {value!r}"
                )
        fixed = {k: (tuple(v) if isinstance(v, list) else v) for k, v in table.items()}
        try:
            kwargs[name] = dataclasses.replace(default, **fixed)
        except GrasptraceError as exc:
            raise ConfigError(f"{source}: [{name}]: {exc}") from None
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"{source}: [{name}]: {exc}") from None
    return Config(**kwargs)


def load_config(path: str | pathlib.Path | None) -> Config:
    """Read a TOML configuration file (None gives the defaults)."""
    if path is None:
        return Config()
    path = pathlib.Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: TOML syntax error: {exc}") from None
    return config_from_dict(data, source=str(path))
