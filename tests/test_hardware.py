"""Checks against a real Shimmer3, run only with ``pytest --shimmer-port /dev/rfcomm0``.

They leave the unit at 51.2 Hz with the IMU sensors (LN accel, gyro, mag, WR accel, battery).
"""

import time

import numpy as np
import pytest

from shimmerlive.device import protocol as P
from shimmerlive.device.session import DeviceSession, SessionSettings
from shimmerlive.records import SampleBlock

pytestmark = pytest.mark.hardware


@pytest.fixture
def session(shimmer_port):
    s = DeviceSession(shimmer_port, label="hw", settings=SessionSettings(command_timeout_s=3.0))
    s.open()
    yield s
    s.close()


def _stream(session, seconds):
    session.start()
    blocks = []
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        blocks += [i for i in session.read() if isinstance(i, SampleBlock)]
    session.stop()
    blocks += [i for i in session.read() if isinstance(i, SampleBlock)]
    return blocks


def test_initialise_reads_versions_layout_and_calibration(session):
    cfg = session.initialise()
    assert cfg.firmware.ident in (1, 3), f"unexpected firmware {cfg.firmware}"
    assert cfg.hardware_id == 3
    assert cfg.channel_ids, "the unit reports no channels"
    assert 0 < cfg.sample_rate_hz <= 32768
    for sensor, c in cfg.calibration.items():
        assert np.all(np.isfinite(c.sensitivity)) and np.all(c.sensitivity != 0), sensor


def test_streams_imu_at_the_configured_rate(session):
    session.initialise()
    cfg = session.configure(
        rate_hz=51.2, sensors=int(P.IMU_SENSORS), ranges={"gyro": 1, "accel_wr": 0}
    )
    assert cfg.divider == 640 and set(cfg.channel_names) >= {"gyro_x", "accel_ln_z", "mag_y"}
    blocks = _stream(session, 5.0)
    n = sum(len(b) for b in blocks)
    assert n >= 200, f"only {n} samples in 5 s at 51.2 Hz"
    t = np.concatenate([b.t_s for b in blocks])
    rate = (len(t) - 1 + session.lost_samples) / (t[-1] - t[0])
    assert rate == pytest.approx(51.2, rel=0.01)
    acc = np.concatenate([b.channels["accel_ln"] for b in blocks])
    # a unit at rest (or moved gently) sees about 1 g
    assert 7.0 < float(np.median(np.linalg.norm(acc, axis=1))) < 12.5
    assert session.decoder.resyncs == 0


def test_battery_and_stop(session):
    cfg = session.initialise()
    if cfg.firmware.ident != 3:
        pytest.skip("battery requests need LogAndStream")
    session.start()
    session.request_battery()
    deadline = time.monotonic() + 3
    while session.battery_mv is None and time.monotonic() < deadline:
        session.read()
    session.stop()
    assert session.battery_mv is not None and 3000 < session.battery_mv < 4400
    session.read()  # drain what arrived before the stop ACK
    quiet = []
    for _ in range(10):
        quiet += [i for i in session.read() if isinstance(i, SampleBlock)]
    assert not quiet, "data kept arriving after stop streaming"
