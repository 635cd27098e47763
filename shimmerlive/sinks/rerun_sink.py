"""The Rerun sink, under the module name its first callers import (``shimmerlive.sinks.rerun``
is the package)."""

from shimmerlive.sinks.rerun import APPLICATION_ID, RerunSink, default_blueprint
from shimmerlive.sinks.rerun.paths import SAMPLE, SENSOR_TIME, WALL_TIME, entity

__all__ = [
    "APPLICATION_ID",
    "SAMPLE",
    "SENSOR_TIME",
    "WALL_TIME",
    "RerunSink",
    "default_blueprint",
    "entity",
]
