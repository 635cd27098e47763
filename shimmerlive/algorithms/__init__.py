"""Gait algorithms (pure numpy). ``create_engine`` picks a preset by name."""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

from shimmerlive.algorithms.base import DeviceResult, EngineOutput, GaitEngine
from shimmerlive.errors import ConfigError
from shimmerlive.records import DeviceInfo

if TYPE_CHECKING:
    from shimmerlive.algorithms.walks import SessionWalks

PRESETS: dict[str, str] = {
    "default": "shimmerlive.algorithms.engine:DefaultEngine",
    "thesis": "shimmerlive.algorithms.thesis:ThesisEngine",
}

__all__ = ["PRESETS", "DeviceResult", "EngineOutput", "GaitEngine", "create_engine"]


def create_engine(
    preset: str,
    info: DeviceInfo,
    settings: Mapping[str, Any] | None = None,
    *,
    session_walks: SessionWalks | None = None,
) -> GaitEngine:
    """A new engine of ``preset`` for the device ``info`` (its sample rate and placement).

    ``settings`` overrides the preset's defaults by name; unknown names raise ConfigError.
    ``session_walks``: the walk numbers shared by the run's units (their unlabelled walks'
    names); by default the engine's own.
    """
    if preset not in PRESETS:
        raise ConfigError(f"unknown preset {preset!r}; choose one of: {', '.join(sorted(PRESETS))}")
    module_name, _, class_name = PRESETS[preset].partition(":")
    cls = getattr(importlib.import_module(module_name), class_name)
    engine: GaitEngine = cls(info, settings, session_walks=session_walks)
    return engine
