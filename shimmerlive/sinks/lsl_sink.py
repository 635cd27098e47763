"""Lab Streaming Layer (LSL) outlets for a run, and an inlet for external markers.

Streams (docs/lsl.md):

- ``IMU``, one per unit, named ``shimmerlive <label>``: the calibrated IMU channels the unit
  streams (``accel_ln``, ``accel_wr``, ``gyro``, ``mag``, three axes each, in that order) as
  float32 at the unit's nominal rate; the stream description lists each channel's label, unit
  and type, and the unit's name, placement and side. ``source_id`` is the unit's Bluetooth
  address when the device layer recorded one, else ``shimmerlive:<unit name or label>``.
- ``Gait``, named ``shimmerlive gait``, irregular rate, one string channel: each gait event and
  each stride with its parameters as a JSON object.
- ``Markers``, named ``shimmerlive labels``, irregular rate, one string channel: session labels
  (their text; the JSON form with start and end in the description of the stream's samples is
  not needed by LabRecorder).

An inlet thread resolves every other ``Markers`` stream (e.g. PsychoPy's) and hands each sample
to the run as an :class:`ExternalMarker`: through the ``on_marker`` callback (called on the
inlet thread, so it must be thread-safe) and through :meth:`LslSink.take_markers`, which drains a
thread-safe queue from any thread.

Timestamps are LSL time (``pylsl.local_clock()``, the host's monotonic clock). A sample's LSL time
is its device time mapped to host time: by ``to_host_s`` when the run provides a device-clock →
host-time fit, else anchored once at the unit's first block (its host receive time when known)
and advanced by the device clock, so the stream is as smooth as the device clock.

By default LSL stays on this machine (``scope="machine"``: discovery on the loopback interface,
outlets listening on 127.0.0.1); ``scope="lab"`` opens the streams to the lab network, where
LabRecorder usually runs on another computer. The scope is process-wide and fixed by the first
sink opened.
"""

from __future__ import annotations

import bisect
import json
import logging
import math
import queue
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from shimmerlive.device.unit import streamed_sensors
from shimmerlive.errors import ConfigError
from shimmerlive.records import CHANNEL_UNITS, IMU_CHANNELS, DeviceInfo, Label, SampleBlock
from shimmerlive.sinks.base import RunContext, RunEnd, RunItem, Sink

if TYPE_CHECKING:
    from shimmerlive.algorithms.base import EngineOutput

logger = logging.getLogger(__name__)

__all__ = ["ExternalMarker", "LslSink", "imu_source_id"]

IMU_TYPE = "IMU"
GAIT_TYPE = "Gait"
MARKERS_TYPE = "Markers"
GAIT_STREAM = "shimmerlive gait"
LABEL_STREAM = "shimmerlive labels"
_CHANNEL_TYPES = {"accel_ln": "Acc", "accel_wr": "Acc", "gyro": "Gyro", "mag": "Mag"}
_ADDRESS_KEYS = ("bt_address", "bluetooth_address", "mac", "address")

_config_lock = threading.Lock()
_configured_scope: str | None = None


@dataclass(frozen=True, slots=True)
class ExternalMarker:
    """A marker from another LSL ``Markers`` stream: its text, its LSL time stamp, the host
    wall-clock time it corresponds to (ns) and the stream it came from."""

    text: str
    lsl_time_s: float
    host_time_ns: int
    stream: str


def imu_source_id(info: DeviceInfo) -> str:
    """The ``source_id`` of a unit's IMU stream: its Bluetooth address when recorded, else
    ``shimmerlive:`` and the unit's name (or session label): stable across runs, so LabRecorder
    can recover the stream after a reconnect."""
    for key in _ADDRESS_KEYS:
        value = str(info.extra.get(key, "")).strip()
        if value:
            return value.upper()
    return f"shimmerlive:{info.name or info.device}"


def _configure(scope: str) -> Any:
    """Import pylsl with the scope's configuration (once per process)."""
    global _configured_scope
    if scope not in ("machine", "lab"):
        raise ConfigError(f"LSL scope {scope!r}: use 'machine' or 'lab'")
    try:
        import pylsl
    except Exception as exc:  # ImportError, or liblsl missing (RuntimeError)
        raise ConfigError(
            f"LSL is not available ({exc}); install it with: pip install pylsl"
        ) from None
    with _config_lock:
        if _configured_scope is None:
            # liblsl's log at warnings and errors: its INFO lines (its configuration, its build)
            # went to the terminal at every start
            quiet = "[log]\nlevel = -1\n"
            if scope == "machine":
                pylsl.set_config_content(
                    "[multicast]\nResolveScope = machine\nListenAddress = 127.0.0.1\n"
                    "[ports]\nIPv6 = disable\n" + quiet
                )
            else:
                pylsl.set_config_content(quiet)
            _configured_scope = scope
        elif _configured_scope != scope:
            logger.warning(
                "LSL scope %r asked, but this process already uses %r", scope, _configured_scope
            )
    return pylsl


class LslSink(Sink):
    """LSL outlets of one run (see the module docstring).

    Parameters
    ----------
    on_marker
        Called on the inlet thread with each :class:`ExternalMarker` (must be thread-safe);
        markers are also queued for :meth:`take_markers`.
    listen_markers
        Whether to open the inlet for external markers.
    to_host_s
        ``(device, device_times_s) -> host_times_s`` (seconds of the host's wall clock): the
        device-clock → host-time mapping of the run, when it has one.
    scope
        ``"machine"`` (default) or ``"lab"`` (see the module docstring).
    """

    name = "LSL streams"

    def __init__(
        self,
        *,
        on_marker: Callable[[ExternalMarker], None] | None = None,
        listen_markers: bool = True,
        to_host_s: Callable[[str, np.ndarray], np.ndarray] | None = None,
        scope: str = "machine",
    ) -> None:
        self._lsl = _configure(scope)
        self._on_marker = on_marker
        self._listen = listen_markers
        self._to_host_s = to_host_s
        self._infos: dict[str, DeviceInfo] = {}
        self._imu: dict[str, tuple[Any, tuple[str, ...]]] = {}
        self._anchor: dict[str, tuple[float, float]] = {}  # device: (device t, LSL t)
        self._gait: Any = None
        self._labels: Any = None
        self._own_ids: set[str] = set()
        self._markers: queue.SimpleQueue[ExternalMarker] = queue.SimpleQueue()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._session = ""
        self.samples_pushed: dict[str, int] = {}
        self._labels_pushed: set[tuple[str, float]] = set()
        # labels of the input that are not in force yet (a simulated scenario's walks are all
        # known at the start): each goes out when the samples reach its start
        self._due: list[Label] = []
        self._newest_t_s = -math.inf
        # LSL time = host wall time + this offset (both clocks read together once)
        self._wall_to_lsl = self._lsl.local_clock() - time.time()

    # -- the sink interface -------------------------------------------------------------------

    def open(self, ctx: RunContext) -> None:
        lsl = self._lsl
        self._session = str(ctx.session.get("name", "") or "session")
        for info in ctx.devices:
            self._infos[info.device] = info
            sensors = streamed_sensors(info)
            if sensors:
                self._open_imu(info.device, tuple(n for n in IMU_CHANNELS if n in sensors), None)
        gait_id = f"shimmerlive:{self._session}:gait"
        label_id = f"shimmerlive:{self._session}:labels"
        self._gait = lsl.StreamOutlet(
            self._string_info(GAIT_STREAM, GAIT_TYPE, gait_id, "gait events and strides (JSON)")
        )
        self._labels = lsl.StreamOutlet(
            self._string_info(LABEL_STREAM, MARKERS_TYPE, label_id, "session labels")
        )
        self._own_ids = {gait_id, label_id}
        if self._listen:
            self._thread = threading.Thread(
                target=self._listen_loop, name="shimmerlive-lsl-markers", daemon=True
            )
            self._thread.start()

    def log_samples(self, block: SampleBlock) -> None:
        if len(block) == 0:
            return
        outlet, names = self._imu_outlet(block)
        cols = [
            np.asarray(block.channels[n], dtype=np.float32).reshape(len(block), -1) for n in names
        ]
        data = np.ascontiguousarray(np.hstack(cols), dtype=np.float32)
        stamps = self._lsl_times(block.device, np.asarray(block.t_s, dtype=float), block)
        outlet.push_chunk(data, stamps.tolist())
        self.samples_pushed[block.device] = self.samples_pushed.get(block.device, 0) + len(block)
        self._newest_t_s = max(self._newest_t_s, float(block.t_s[-1]))
        while self._due and self._due[0].start_s <= self._newest_t_s:
            self._push_label(self._due.pop(0))

    def log_output(self, device: str, out: EngineOutput) -> None:
        from shimmerlive.report import stride_dict

        if self._gait is None:
            return
        for ev in out.events:
            self._push_gait(
                device,
                ev.t_s,
                {"kind": ev.kind, "device": device, "t_s": ev.t_s, "sample": ev.sample},
            )
        for s in out.strides:
            d = stride_dict(s)
            d.update(
                kind="stride",
                device=device,
                stride_time_s=_num(s.stride_time_s),
                stance_percent=_num(s.stance_percent),
                max_sensor_lift_m=_num(s.max_sensor_lift_m),
                ic_angle_deg=_num(s.ic_angle_deg),
                tc_angle_deg=_num(s.tc_angle_deg),
                lateral_deviation_m=_num(s.lateral_deviation_m),
            )
            self._push_gait(device, s.end_s, d)

    def log_item(self, item: RunItem) -> None:
        if isinstance(item, Label) and self._labels is not None:
            # a label comes again when the next one closes it (its end set): one marker each
            key = (item.text, item.start_s)
            if key in self._labels_pushed:
                return
            self._labels_pushed.add(key)
            if not item.host_time_ns and item.start_s > self._newest_t_s:
                bisect.insort(self._due, item, key=lambda lab: lab.start_s)
                return
            self._push_label(item)

    def _push_label(self, label: Label) -> None:
        if self._labels is not None:
            self._labels.push_sample([label.text], self._label_time(label))

    def finish(self, end: RunEnd) -> None:
        _ = end

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=3.0)
            self._thread = None
        self._imu.clear()
        self._gait = None
        self._labels = None

    # -- markers from other streams -----------------------------------------------------------

    def take_markers(self) -> list[ExternalMarker]:
        """Every external marker received since the last call (thread-safe)."""
        out = []
        while True:
            try:
                out.append(self._markers.get_nowait())
            except queue.Empty:
                return out

    def _listen_loop(self) -> None:
        lsl = self._lsl
        resolver = lsl.ContinuousResolver(prop="type", value=MARKERS_TYPE)
        inlets: dict[str, Any] = {}
        try:
            while not self._stop.is_set():
                for info in resolver.results():
                    uid = info.uid()
                    if uid in inlets or info.source_id() in self._own_ids:
                        continue
                    if info.channel_format() != lsl.cf_string:
                        continue
                    inlets[uid] = (
                        lsl.StreamInlet(info, processing_flags=lsl.proc_clocksync),
                        info.name(),
                    )
                idle = True
                for inlet, name in list(inlets.values()):
                    sample, stamp = inlet.pull_sample(timeout=0.0)
                    while sample is not None:
                        idle = False
                        self._deliver(
                            ExternalMarker(
                                str(sample[0]),
                                float(stamp),
                                round((float(stamp) - self._wall_to_lsl) * 1e9),
                                name,
                            )
                        )
                        sample, stamp = inlet.pull_sample(timeout=0.0)
                if idle:
                    self._stop.wait(0.05)
        except Exception:  # the inlet must never take the run down
            logger.exception("LSL marker inlet stopped")

    def _deliver(self, marker: ExternalMarker) -> None:
        self._markers.put(marker)
        if self._on_marker is not None:
            try:
                self._on_marker(marker)
            except Exception:
                logger.exception("LSL marker callback failed")

    # -- helpers ------------------------------------------------------------------------------

    def _string_info(self, name: str, kind: str, source_id: str, what: str) -> Any:
        lsl = self._lsl
        info = lsl.StreamInfo(name, kind, 1, lsl.IRREGULAR_RATE, lsl.cf_string, source_id)
        desc = info.desc()
        desc.append_child_value("manufacturer", "shimmerlive")
        desc.append_child_value("content", what)
        return info

    def _imu_outlet(self, block: SampleBlock) -> tuple[Any, tuple[str, ...]]:
        have = self._imu.get(block.device)
        names = tuple(n for n in IMU_CHANNELS if n in block.channels)
        if have is not None and have[1] == names:
            return have
        if have is not None:
            raise ValueError(
                f"{block.device}: its channels changed during the run "
                f"({', '.join(have[1])} → {', '.join(names)})"
            )
        return self._open_imu(block.device, names, block.units)

    def _open_imu(
        self, device: str, names: tuple[str, ...], units: Mapping[str, str] | None
    ) -> tuple[Any, tuple[str, ...]]:
        """The unit's IMU outlet (at ``open`` when its configuration says what it streams, so
        an inlet can connect before the first sample; else at its first block)."""
        lsl = self._lsl
        info_dev = self._infos.get(device, DeviceInfo(device))
        rate = info_dev.sample_rate_hz if info_dev.sample_rate_hz > 0 else lsl.IRREGULAR_RATE
        info = lsl.StreamInfo(
            f"shimmerlive {device}",
            IMU_TYPE,
            3 * len(names),
            rate,
            lsl.cf_float32,
            imu_source_id(info_dev),
        )
        desc = info.desc()
        desc.append_child_value("manufacturer", "Shimmer")
        desc.append_child_value("model", "Shimmer3")
        desc.append_child_value("unit_name", info_dev.name)
        desc.append_child_value("placement", info_dev.placement)
        desc.append_child_value("side", info_dev.side)
        channels = desc.append_child("channels")
        units = units or CHANNEL_UNITS
        for n in names:
            for axis in "xyz":
                ch = channels.append_child("channel")
                ch.append_child_value("label", f"{n}_{axis}")
                ch.append_child_value("unit", units.get(n, CHANNEL_UNITS.get(n, "")))
                ch.append_child_value("type", _CHANNEL_TYPES[n])
        outlet = lsl.StreamOutlet(info, chunk_size=0, max_buffered=360)
        self._imu[device] = (outlet, names)
        return outlet, names

    def _lsl_times(self, device: str, t_s: np.ndarray, block: SampleBlock | None) -> np.ndarray:
        if self._to_host_s is not None:
            return np.asarray(self._to_host_s(device, t_s), dtype=float) + self._wall_to_lsl
        anchor = self._anchor.get(device)
        if anchor is None:
            if block is not None and block.host_time_ns is not None and len(block.host_time_ns):
                lsl_t = float(block.host_time_ns[0]) / 1e9 + self._wall_to_lsl
            else:
                lsl_t = float(self._lsl.local_clock())
            anchor = (float(t_s[0]), lsl_t)
            self._anchor[device] = anchor
        return anchor[1] + (t_s - anchor[0])

    def _push_gait(self, device: str, t_s: float, payload: dict[str, Any]) -> None:
        stamp = float(self._lsl_times(device, np.array([t_s]), None)[0])
        self._gait.push_sample([json.dumps(payload, allow_nan=False)], stamp)

    def _label_time(self, label: Label) -> float:
        if label.host_time_ns:
            return label.host_time_ns / 1e9 + self._wall_to_lsl
        for device in self._anchor:
            return float(self._lsl_times(device, np.array([label.start_s]), None)[0])
        return float(self._lsl.local_clock())


def _num(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None
