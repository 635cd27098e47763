"""The Rerun output: the one module tree that imports ``rerun`` (docs/rerun.md).

``paths`` (entity paths, names, colours), ``mapframe`` and ``documents`` are pure; ``columns``
batches rows into chunks, ``blueprint`` lays out the viewer, ``sink`` is the
:class:`~shimmerlive.sinks.base.Sink`.
"""

from shimmerlive.sinks.rerun.blueprint import default_blueprint
from shimmerlive.sinks.rerun.sink import APPLICATION_ID, RerunSink

__all__ = ["APPLICATION_ID", "RerunSink", "default_blueprint"]
