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
import pathlib
import tomllib
from dataclasses import dataclass, field
from typing import Any

from grasptrace.errors import ConfigError, GrasptraceError
from grasptrace.fingers import FingersConfig
from grasptrace.grasp import GraspConfig
from grasptrace.localization import LocalizationConfig
from grasptrace.moves import MovesConfig
from grasptrace.profiles import ProfilesConfig
from grasptrace.registration import RegistrationConfig
from grasptrace.repetition import RepetitionConfig
from grasptrace.robot import RobotConfig
from grasptrace.search import SearchConfig
from grasptrace.segmentation import SegmentationConfig
from grasptrace.taxonomy import TaxonomyConfig

__all__ = ["LocalizationConfig", "GraspConfig", "Config", "load_config", "config_to_dict"]


@dataclass(frozen=True)
class Config:
    """Every parameter of the analysis."""

    profiles: ProfilesConfig = field(default_factory=ProfilesConfig)
    segmentation: SegmentationConfig = field(default_factory=SegmentationConfig)
    moves: MovesConfig = field(default_factory=MovesConfig)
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
