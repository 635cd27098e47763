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
