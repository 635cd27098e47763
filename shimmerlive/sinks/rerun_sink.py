"""The Rerun sink: the one module that imports ``rerun``. It owns the entity paths, the default
blueprint and the colours (docs/interfaces.md, "Rerun").

Timelines: ``sensor_time`` (duration from the device clock, unwrapped), ``sample`` (sequence),
``wall_time`` (host receive time, when known). Samples are sent in batches with
``send_columns``; never one ``log`` call per sample.

Called on the thread that owns the sink (the processing thread live, the main thread offline).
A viewer that goes away never costs data: the file sink keeps everything.
"""

from __future__ import annotations

import logging
import socket
import subprocess
import uuid
from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt
import rerun as rr
import rerun.blueprint as rrb

from shimmerlive.algorithms.base import EngineOutput
from shimmerlive.errors import RecordingError
from shimmerlive.records import DeviceInfo, FloatArray, Label, LinkGap, SampleBlock
from shimmerlive.sinks.viewer import rerun_binary

logger = logging.getLogger(__name__)

APPLICATION_ID = "shimmerlive"
SENSOR_TIME = "sensor_time"
SAMPLE = "sample"
WALL_TIME = "wall_time"

XYZ_COLOURS = [[231, 76, 60], [39, 174, 96], [52, 120, 219]]
DEVICE_COLOURS = [[255, 140, 0], [0, 170, 255], [200, 80, 200], [120, 200, 80]]
TRUTH_COLOUR = [160, 160, 160]

IMU_ENTITIES = {"accel_ln": "imu/accel", "gyro": "imu/gyro", "mag": "imu/mag"}
GAIT_SERIES = ("stride_length", "stride_velocity", "step_frequency")
GAIT_COLOURS = ([255, 140, 0], [0, 200, 200], [230, 230, 90])


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def entity(device: str, path: str) -> str:
    """The entity path ``/{device}/{path}``."""
    return f"/{device}/{path}"


def default_blueprint(devices: Sequence[str]) -> rrb.Blueprint:
    """Signals and gait on the left (one column per device), map, 3D and labels on the right."""
    columns = []
    for dev in devices:
        views: list[Any] = [
            rrb.TimeSeriesView(origin=entity(dev, "imu/accel"), name=f"{dev}: accel (m/s²)"),
            rrb.TimeSeriesView(origin=entity(dev, "imu/gyro"), name=f"{dev}: gyro (deg/s)"),
            rrb.TimeSeriesView(origin=entity(dev, "steps"), name=f"{dev}: step detector"),
            rrb.TimeSeriesView(
                origin=entity(dev, "gait"),
                contents=[
                    entity(dev, "gait/stride_length"),
                    entity(dev, "gait/stride_velocity"),
                ],
                name=f"{dev}: stride length (m), velocity (m/s)",
            ),
            rrb.TimeSeriesView(
                origin=entity(dev, "gait/step_frequency"), name=f"{dev}: step frequency (ppm)"
            ),
        ]
        columns.append(rrb.Vertical(*views))
    right = rrb.Vertical(
        rrb.Spatial2DView(origin="/map", name="trajectory, north up (m)"),
        rrb.Spatial3DView(origin="/world", name="orientation and position"),
        rrb.TextLogView(origin="/session", name="labels and events"),
        row_shares=[3, 2, 1],
    )
    return rrb.Blueprint(
        rrb.Horizontal(*columns, right, column_shares=[3] * len(columns) + [2]),
        rrb.TimePanel(timeline=SENSOR_TIME, play_state="following"),
        collapse_panels=True,
    )


def _map_xy(xy: npt.ArrayLike) -> FloatArray:
    """ENU (x east, y north) to the 2D view's image coordinates (y down): north up."""
    a = np.array(xy, dtype=float).reshape(-1, 2)
    a[:, 1] = -a[:, 1]
    return a


#: distance from the start after which the trajectory's start heading is aligned with the
#: known path's first leg
ALIGN_AFTER_M = 2.0


class RerunSink:
    """Logs samples, detector internals, events, strides, poses and labels to one recording."""

    def __init__(
        self,
        rec: rr.RecordingStream,
        devices: Sequence[DeviceInfo],
    ) -> None:
        self._rec = rec
        self._devices = {d.device: d for d in devices}
        self._trajectory: dict[str, list[tuple[float, float]]] = {d: [] for d in self._devices}
        self._colour = {
            d: DEVICE_COLOURS[i % len(DEVICE_COLOURS)] for i, d in enumerate(self._devices)
        }
        self._closed = False
        self._path_heading: float | None = None  # first leg of the known path, rad from east
        self._rotation: dict[str, float] = {}  # per device, once aligned
        self._log_static()

    # ---- construction -------------------------------------------------------------------
    @classmethod
    def to_file(
        cls,
        path: str,
        *,
        devices: Sequence[DeviceInfo],
        application: str = "",
        recording_id: str | None = None,
    ) -> RerunSink:
        """A sink writing ``path`` (.rrd) with the default blueprint."""
        rec = rr.RecordingStream(
            APPLICATION_ID,
            recording_id=recording_id or f"{application or 'session'}-{uuid.uuid4()}",
        )
        try:
            rec.save(path, default_blueprint=default_blueprint([d.device for d in devices]))
        except Exception as exc:  # rerun raises plain exceptions for bad paths
            raise RecordingError(f"{path}: cannot write Rerun recording ({exc})") from None
        return cls(rec, devices)

    @classmethod
    def to_viewer(
        cls,
        *,
        devices: Sequence[DeviceInfo],
        save_path: str | None = None,
        port: int | None = None,
        application: str = "",
    ) -> tuple[RerunSink, subprocess.Popen[bytes]]:
        """Spawn a Rerun viewer bound to loopback and stream to it (and to ``save_path``).

        Returns the sink and the viewer process. A viewer closed mid-session costs no data:
        the file sink keeps everything.
        """
        port = port or _free_port()
        viewer = subprocess.Popen(
            [rerun_binary(), "--bind", "127.0.0.1", "--port", str(port)],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        rec = rr.RecordingStream(APPLICATION_ID, recording_id=f"{application}-{uuid.uuid4()}")
        sinks: list[Any] = [rr.GrpcSink(f"rerun+http://127.0.0.1:{port}/proxy")]
        if save_path is not None:
            sinks.insert(0, rr.FileSink(save_path))
        try:
            rec.set_sinks(*sinks, default_blueprint=default_blueprint([d.device for d in devices]))
        except Exception as exc:
            viewer.terminate()
            raise RecordingError(f"cannot start Rerun sinks ({exc})") from None
        return cls(rec, devices), viewer

    @classmethod
    def in_memory(cls, *, devices: Sequence[DeviceInfo]) -> tuple[RerunSink, Any]:
        """A sink into memory (tests); returns the sink and the memory recording."""
        rec = rr.RecordingStream(APPLICATION_ID, recording_id=f"memory-{uuid.uuid4()}")
        mem = rec.memory_recording()
        return cls(rec, devices), mem

    # ---- static -------------------------------------------------------------------------
    def _log_static(self) -> None:
        rec = self._rec
        rec.log("/world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        for dev, info in self._devices.items():
            rec.log(
                entity(dev, "info"),
                rr.AnyValues(
                    name=info.name or dev,
                    placement=info.placement,
                    side=info.side,
                    sample_rate_hz=float(info.sample_rate_hz),
                    firmware=info.firmware,
                ),
                static=True,
            )
            for key, ent in IMU_ENTITIES.items():
                rec.log(
                    entity(dev, ent),
                    rr.SeriesLines(
                        names=[f"{key} x", f"{key} y", f"{key} z"], colors=XYZ_COLOURS, widths=1.0
                    ),
                    static=True,
                )
            for name, colour in zip(GAIT_SERIES, GAIT_COLOURS, strict=True):
                rec.log(
                    entity(dev, f"gait/{name}"),
                    rr.SeriesPoints(names=[name], colors=[colour], marker_sizes=[3.0]),
                    static=True,
                )
            rec.log(
                entity(dev, "steps/events"),
                rr.SeriesPoints(names=["stance events"], markers=["cross"], marker_sizes=[4.0]),
                static=True,
            )
            rec.log(
                f"/world/{dev}/axes",
                rr.Arrows3D(vectors=np.eye(3) * 0.2, colors=XYZ_COLOURS),
                static=True,
            )

    def log_truth_path(self, path_xy_m: Sequence[Sequence[Sequence[float]]]) -> None:
        """The known path(s) of the walk, static, under ``/map/truth``.

        Without a compass the start heading of the estimated trajectory is unknowable; once a
        device has walked ``ALIGN_AFTER_M`` its map trajectory is rotated about its start so that
        it leaves along the known path's first leg (the report keeps the unrotated positions).
        """
        strips = [np.asarray(p, dtype=float) for p in path_xy_m if len(p) >= 2]
        if not strips:
            return
        first = strips[0]
        for point in first[1:]:
            d = point - first[0]
            if np.hypot(*d) > 1e-6:
                self._path_heading = float(np.arctan2(d[1], d[0]))
                break
        self._rec.log(
            "/map/truth",
            rr.LineStrips2D([_map_xy(p) for p in strips], colors=[TRUTH_COLOUR], radii=0.03),
            static=True,
        )

    def _map_points(self, device: str, traj: list[tuple[float, float]]) -> FloatArray:
        pts = np.asarray(traj, dtype=float)
        if self._path_heading is None:
            return _map_xy(pts)
        if device not in self._rotation:
            far = np.flatnonzero(np.hypot(*(pts - pts[0]).T) >= ALIGN_AFTER_M)
            if not len(far):
                return _map_xy(pts)
            d = pts[far[0]] - pts[0]
            self._rotation[device] = self._path_heading - float(np.arctan2(d[1], d[0]))
        a = self._rotation[device]
        rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        return _map_xy((pts - pts[0]) @ rot.T + pts[0])

    # ---- dynamic ------------------------------------------------------------------------
    def log_samples(self, block: SampleBlock) -> None:
        """A block of calibrated samples: IMU channels and any other signal."""
        n = len(block)
        if n == 0:
            return
        dev = block.device
        indexes = [
            rr.TimeColumn(SENSOR_TIME, duration=block.t_s),
            rr.TimeColumn(SAMPLE, sequence=block.seq),
        ]
        if block.host_time_ns is not None:
            indexes.append(
                rr.TimeColumn(WALL_TIME, timestamp=block.host_time_ns.astype("datetime64[ns]"))
            )
        for name, values in block.channels.items():
            ent = IMU_ENTITIES.get(name) or f"signals/{name}"
            arr = np.asarray(values, dtype=float)
            if arr.ndim == 1:
                arr = arr[:, None]
            self._rec.send_columns(
                entity(dev, ent), indexes=indexes, columns=rr.Scalars.columns(scalars=arr)
            )

    def log_output(self, device: str, out: EngineOutput) -> None:
        """Whatever the engine made final: detector internals, events, strides, poses."""
        rec = self._rec
        for name, (t, v) in out.diagnostics.items():
            if len(t):
                vals = np.asarray(v, dtype=float)
                rec.send_columns(
                    entity(device, name),
                    indexes=[rr.TimeColumn(SENSOR_TIME, duration=np.asarray(t, dtype=float))],
                    columns=rr.Scalars.columns(scalars=vals if vals.ndim > 1 else vals[:, None]),
                )
        if out.events:
            codes = {"stance_start": 1.0, "stance_end": -1.0, "mid_stance": 0.0}
            rec.send_columns(
                entity(device, "steps/events"),
                indexes=[rr.TimeColumn(SENSOR_TIME, duration=[e.t_s for e in out.events])],
                columns=rr.Scalars.columns(scalars=[codes[e.kind] for e in out.events]),
            )
            rec.send_columns(
                entity(device, "steps/log"),
                indexes=[rr.TimeColumn(SENSOR_TIME, duration=[e.t_s for e in out.events])],
                columns=rr.TextLog.columns(
                    text=[e.kind for e in out.events], level=["DEBUG"] * len(out.events)
                ),
            )
        for s in out.strides:
            rec.set_time(SENSOR_TIME, duration=s.end_s)
            rec.log(entity(device, "gait/stride_length"), rr.Scalars([s.length_m]))
            rec.log(entity(device, "gait/stride_velocity"), rr.Scalars([s.velocity_mps]))
            rec.log(entity(device, "gait/step_frequency"), rr.Scalars([s.cadence_ppm]))
            traj = self._trajectory.setdefault(device, [])
            traj.append((float(s.position_xy_m[0]), float(s.position_xy_m[1])))
            pts = self._map_points(device, traj)
            colour = self._colour.get(device, [255, 255, 255])
            rec.log(
                f"/map/{device}/trajectory",
                rr.LineStrips2D([pts], colors=[colour], radii=0.04),
            )
            rec.log(f"/map/{device}/position", rr.Points2D(pts[-1:], radii=0.12, colors=[colour]))
        if out.poses:
            t = np.array([p.t_s for p in out.poses])
            q = np.array([p.quat_wxyz for p in out.poses], dtype=float)
            rec.send_columns(
                f"/world/{device}",
                indexes=[rr.TimeColumn(SENSOR_TIME, duration=t)],
                columns=rr.Transform3D.columns(
                    translation=np.array([p.position_m for p in out.poses], dtype=float),
                    quaternion=q[:, [1, 2, 3, 0]],  # Rerun wants x, y, z, w
                ),
            )

    def log_item(self, item: Label | LinkGap) -> None:
        """A session label or a link gap, in the session log."""
        if isinstance(item, Label):
            self._rec.set_time(SENSOR_TIME, duration=item.start_s)
            self._rec.log("/session/labels", rr.TextLog(item.text, level="INFO"))
        elif isinstance(item, LinkGap):
            self._rec.set_time(SENSOR_TIME, duration=item.start_s)
            self._rec.log(
                "/session/labels",
                rr.TextLog(
                    f"{item.device}: gap of {item.lost_samples} samples "
                    f"({item.end_s - item.start_s:.2f} s) {item.reason}",
                    level="WARN",
                ),
            )

    def close(self) -> None:
        """Flush and close the sinks; a viewer that is gone is not an error."""
        if self._closed:
            return
        self._closed = True
        try:
            self._rec.flush(timeout_sec=5.0)
        except Exception as exc:  # viewer gone / timeout: the file sink already has the data
            logger.warning("Rerun flush did not finish: %s", exc)
        try:
            self._rec.disconnect()
        except Exception as exc:
            logger.warning("Rerun disconnect failed: %s", exc)
