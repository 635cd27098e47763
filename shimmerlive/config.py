"""Processing settings files (``process --config FILE.toml``): load and validate.

A settings file names a preset and overrides its settings by name::

    preset = "default"          # or "thesis"
    [settings]
    zupt_threshold = 3e5        # any setting of the preset, in its documented unit

Unknown top-level keys are refused here; unknown settings are refused by the preset itself,
so every typo gets a one-line error naming the key.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from shimmerlive.errors import ConfigError

_TOP_KEYS = {"preset", "settings"}


@dataclass(frozen=True, slots=True)
class ProcessingConfig:
    """Which preset to run and the settings that override its defaults."""

    preset: str = "default"
    settings: dict[str, Any] = field(default_factory=dict)
    preset_given: bool = False  # the file names its preset


def load_processing_config(path: str | Path) -> ProcessingConfig:
    """Read a settings TOML file; ConfigError with the file and key on any problem."""
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"{p}: settings file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{p}: cannot read settings file ({exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML ({exc})") from None
    unknown = set(data) - _TOP_KEYS
    if unknown:
        raise ConfigError(
            f"{p}: unknown key(s) {', '.join(sorted(unknown))}; "
            "a settings file has 'preset' and a [settings] table"
        )
    preset = data.get("preset", "default")
    if not isinstance(preset, str):
        raise ConfigError(f'{p}: \'preset\' must be a string such as "default" or "thesis"')
    settings = data.get("settings", {})
    if not isinstance(settings, dict):
        raise ConfigError(f"{p}: 'settings' must be a table ([settings])")
    return ProcessingConfig(preset=preset, settings=dict(settings), preset_given="preset" in data)
