import numpy as np

from shimmerlive.algorithms.base import EngineOutput
from shimmerlive.records import DeviceInfo, GaitEvent, Label, Pose, SampleBlock, Stride
from shimmerlive.sinks.rerun_sink import RerunSink
from tests.rrd_helpers import column, rows_per_entity, scalars


def _block(n=500, dev="right"):
    t = np.arange(n) / 51.2
    rng = np.random.default_rng(0)
    return SampleBlock(
        dev,
        t,
        np.arange(n, dtype=np.int64),
        {
            "accel_ln": rng.normal(size=(n, 3)),
            "gyro": rng.normal(size=(n, 3)),
            "mag": rng.normal(size=(n, 3)),
            "battery": np.full(n, 3700.0),
        },
        host_time_ns=(1_700_000_000_000_000_000 + t * 1e9).astype(np.int64),
    )


def test_samples_and_outputs_land_on_interface_entities(tmp_path):
    path = tmp_path / "s.rrd"
    sink = RerunSink.to_file(str(path), devices=[DeviceInfo(device="right", sample_rate_hz=51.2)])
    block = _block()
    sink.log_samples(block)
    out = EngineOutput(
        events=[
            GaitEvent("right", "stance_start", 1.0, 51),
            GaitEvent("right", "stance_end", 1.5, 77),
        ],
        strides=[
            Stride("right", 0, 0, 0.5, 1.7, 1.2, 1.0, 0.0, (0.0, 1.2)),
            Stride("right", 1, 0, 1.7, 2.9, 1.1, 0.9, 0.0, (0.0, 2.3)),
        ],
        poses=[Pose("right", 1.0, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0))],
        diagnostics={"steps/variance": (block.t_s, np.linspace(0, 1, len(block)))},
    )
    sink.log_output("right", out)
    sink.log_item(Label("walk 70 ppm #1", 0.0))
    sink.log_truth_path([[[0, 0], [0, 8]]])
    sink.close()

    rows = rows_per_entity(path)
    for ent in (
        "/right/imu/accel",
        "/right/imu/gyro",
        "/right/imu/mag",
        "/right/signals/battery",
        "/right/steps/variance",
        "/right/steps/events",
        "/right/gait/stride_length",
        "/right/gait/stride_velocity",
        "/right/gait/step_frequency",
        "/world/right",
        "/map/right/trajectory",
        "/map/truth",
        "/session/labels",
    ):
        assert ent in rows, ent
    acc = scalars(path, "/right/imu/accel")
    np.testing.assert_allclose(acc, block.channels["accel_ln"])
    np.testing.assert_allclose(scalars(path, "/right/gait/stride_length").ravel(), [1.2, 1.1])
    np.testing.assert_allclose(
        scalars(path, "/right/gait/step_frequency").ravel(), [120 / 1.2, 120 / 1.2]
    )
    assert column(path, "/session/labels", "TextLog:text") == [["walk 70 ppm #1"]]


def test_unwritable_path_is_a_recording_error(tmp_path):
    import pytest

    from shimmerlive.errors import RecordingError

    with pytest.raises(RecordingError):
        RerunSink.to_file(str(tmp_path / "no" / "such" / "dir" / "x.rrd"), devices=[])


def test_map_is_north_up_and_aligned_to_the_known_path(tmp_path):
    path = tmp_path / "m.rrd"
    sink = RerunSink.to_file(str(path), devices=[DeviceInfo(device="r")])
    sink.log_truth_path([[[0.0, 0.0], [0.0, 8.0]]])  # the known path leaves north
    # the estimate leaves east (its start heading is arbitrary without a compass)
    strides = [Stride("r", k, 0, k, k + 1.0, 1.0, 1.0, 0.0, (float(k + 1), 0.0)) for k in range(4)]
    sink.log_output("r", EngineOutput(strides=strides))
    sink.close()
    strips = column(path, "/map/r/trajectory", "LineStrips2D:strips")
    last = np.array(strips[-1][0])
    # rotated about its start onto the path's first leg: north, drawn upwards (image y down)
    np.testing.assert_allclose(last[:, 0], 1.0, atol=1e-9)
    np.testing.assert_allclose(last[:, 1], -np.arange(4.0), atol=1e-9)


def test_viewer_gone_costs_no_data(tmp_path):
    """A live viewer that is not (or no longer) there: the file sink still gets every row."""
    import rerun as rr

    path = tmp_path / "g.rrd"
    rec = rr.RecordingStream("shimmerlive", recording_id="viewer-gone")
    rec.set_sinks(rr.FileSink(str(path)), rr.GrpcSink("rerun+http://127.0.0.1:9/proxy"))
    sink = RerunSink(rec, [DeviceInfo(device="right")])
    block = _block(n=3000)
    sink.log_samples(block)
    sink.close()  # must return (the gRPC sink gives up), not hang
    np.testing.assert_allclose(scalars(path, "/right/imu/gyro"), block.channels["gyro"])
