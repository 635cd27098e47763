"""Reading .rrd files back in tests, without the query layer."""

from __future__ import annotations

from collections import defaultdict

import numpy as np
from rerun.chunk import RrdReader


def rows_per_entity(path) -> dict[str, int]:
    counts: dict[str, int] = defaultdict(int)
    for chunk in RrdReader(str(path)).stream():
        counts[chunk.entity_path] += chunk.to_record_batch().num_rows
    return dict(counts)


def timed_rows_per_entity(path, timeline: str = "sensor_time") -> dict[str, int]:
    """Rows on ``timeline`` per entity (static rows, e.g. styling, not counted)."""
    counts: dict[str, int] = defaultdict(int)
    for chunk in RrdReader(str(path)).stream():
        rb = chunk.to_record_batch()
        if timeline in rb.schema.names:
            counts[chunk.entity_path] += rb.num_rows
    return dict(counts)


def static_entities(path) -> set[str]:
    out = set()
    for chunk in RrdReader(str(path)).stream():
        rb = chunk.to_record_batch()
        if not any(f.metadata and f.metadata.get(b"rerun:kind") == b"index" for f in rb.schema):
            out.add(chunk.entity_path)
    return out


def times_ns(path, entity: str, timeline: str = "sensor_time") -> np.ndarray:
    """The ``timeline`` values (ns) of ``entity``'s rows, in file order."""
    out: list[int] = []
    for chunk in RrdReader(str(path)).stream():
        rb = chunk.to_record_batch()
        if chunk.entity_path == entity and timeline in rb.schema.names:
            out.extend(rb.column(timeline).cast("int64").to_pylist())
    return np.array(out, dtype=np.int64)


def column(path, entity: str, name: str) -> list:
    """All values of column ``name`` (e.g. ``Scalars:scalars``) of ``entity``, in file order."""
    values: list = []
    for chunk in RrdReader(str(path)).stream():
        if chunk.entity_path != entity:
            continue
        rb = chunk.to_record_batch()
        if name in rb.schema.names:
            values.extend(rb.column(rb.schema.names.index(name)).to_pylist())
    return values


def scalars(path, entity: str) -> np.ndarray:
    return np.array([v for v in column(path, entity, "Scalars:scalars") if v is not None])


def _sent_at(reader: RrdReader, entry) -> int:
    latest = 0
    for chunk in reader.stream(store=entry):
        rb = chunk.to_record_batch()
        if "log_time" in rb.schema.names:
            latest = max(latest, *rb.column("log_time").cast("int64").to_pylist())
    return latest


def blueprint_views(path, last: bool = True) -> dict[str, dict]:
    """The views of the blueprint sent last (``last=False``: first) of the file, by view id:
    class, name, origin, contents, for 2D views the visual bounds, for plots the y range."""
    reader = RrdReader(str(path))
    stores = sorted(reader.blueprints(), key=lambda e: _sent_at(reader, e))
    entry = stores[-1] if last else stores[0]
    props: dict[str, dict] = defaultdict(dict)
    for chunk in reader.stream(store=entry):
        rb = chunk.to_record_batch()
        parts = chunk.entity_path.strip("/").split("/")
        if parts[0] != "view":
            continue
        view = props[parts[1]]
        for name in rb.schema.names:
            if ":" in name:
                values = rb.column(name).to_pylist()
                if values and values[-1] is not None:
                    last = values[-1]
                    view[name] = last if name == "ViewContents:query" else last[0] if last else None
    out = {}
    for vid, p in props.items():
        if "ViewBlueprint:class_identifier" not in p:
            continue
        bounds = p.get("VisualBounds2D:range")
        out[vid] = {
            "class": p["ViewBlueprint:class_identifier"],
            "name": p.get("ViewBlueprint:display_name"),
            "origin": p.get("ViewBlueprint:space_origin"),
            "contents": p.get("ViewContents:query"),
            "bounds": bounds,
            "range": p.get("ScalarAxis:range"),
        }
    return out


def entities(path) -> set[str]:
    return {chunk.entity_path for chunk in RrdReader(str(path)).stream()}
