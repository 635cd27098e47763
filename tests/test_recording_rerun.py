"""Rerun decodes the recording's protobuf channels: the calibrated IMU values arrive as written."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import McapReader, RrdReader

from shimmerlive.records import DeviceInfo, Label, RawChunk, SampleBlock, Stride
from shimmerlive.sinks.mcap_recorder import McapRecorder

N = 120
IMU_COLUMN = "shimmerlive.recording.v1.ImuSample:message"


def _block() -> SampleBlock:
    seq = np.arange(N, dtype=np.int64)
    rng = np.random.default_rng(3)
    return SampleBlock(
        device="right",
        t_s=seq / 51.2,
        seq=seq,
        channels={
            "accel_ln": rng.normal(0, 2, (N, 3)),
            "accel_wr": rng.normal(0, 8, (N, 3)),
            "gyro": rng.normal(0, 90, (N, 3)),
            "mag": rng.normal(0, 0.5, (N, 3)),
            "battery": rng.uniform(3600, 4100, N),
        },
        host_time_ns=1_700_000_000_000_000_000 + seq * 19_531_250,
    )


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, SampleBlock, int]:
    path = tmp_path_factory.mktemp("rr") / "session.mcap"
    block = _block()
    with McapRecorder(path, background_flush=False) as rec:
        rec.write_raw(RawChunk("right", 1_700_000_000_000_000_000, b"\xff\x02abc"))
        rec.add_device(DeviceInfo("right", sample_rate_hz=51.2, inquiry=b"\x01\x02"))
        rec.write_samples(block.slice(0, N // 2))
        rec.flush()
        boundary = path.stat().st_size
        rec.write_samples(block.slice(N // 2, N))
        rec.write_label(Label("walk 1", 0.5, 2.0))
        rec.write_event(Stride("right", 0, 0, 0.5, 1.6, 1.25, 1.1, 3.0, (1.0, 0.5)))
    return path, block, boundary


def _imu_rows(chunks) -> tuple[list[dict], list]:
    rows: list[dict] = []
    log_times: list = []
    for chunk in chunks:
        if chunk.entity_path != "/right/imu":
            continue
        rb = chunk.to_record_batch()
        if IMU_COLUMN not in rb.schema.names:
            continue
        for cell in rb.column(IMU_COLUMN).to_pylist():
            rows.extend(cell)
        log_times.extend(rb.column("message_log_time").cast("int64").to_pylist())
    return rows, log_times


def _assert_values(rows: list[dict], block: SampleBlock, n: int) -> None:
    assert len(rows) == n
    for name in ("accel_ln", "accel_wr", "gyro", "mag"):
        got = np.array([[r[name]["x"], r[name]["y"], r[name]["z"]] for r in rows])
        np.testing.assert_array_equal(got, block.channels[name][:n])
    np.testing.assert_array_equal([r["t_s"] for r in rows], block.t_s[:n])
    np.testing.assert_array_equal([r["seq"] for r in rows], block.seq[:n])
    battery = [dict(r["signals"])["battery"] for r in rows]
    np.testing.assert_array_equal(battery, block.channels["battery"][:n])


def test_rerun_mcap_reader_decodes_the_imu_channel(recording) -> None:
    path, block, _ = recording
    rows, log_times = _imu_rows(McapReader(path).stream())
    _assert_values(rows, block, N)
    assert block.host_time_ns is not None
    assert log_times == block.host_time_ns.tolist()  # the timeline is the host receive time


def test_rerun_reads_labels_and_strides(recording) -> None:
    path, _, _ = recording
    found: dict[str, list] = {}
    for chunk in McapReader(path, decoders=["protobuf"]).stream():
        rb = chunk.to_record_batch()
        for name in rb.schema.names:
            if name.endswith(":message"):
                for cell in rb.column(name).to_pylist():
                    found.setdefault(chunk.entity_path, []).extend(cell)
    assert found["/session/labels"][0]["text"] == "walk 1"
    assert found["/session/labels"][0]["end_s"] == 2.0
    assert found["/right/events/stride"][0]["length_m"] == 1.25
    assert found["/right/config"][0]["inquiry"] == b"\x01\x02"


def test_rerun_recovers_a_cut_recording(recording, tmp_path: Path) -> None:
    path, block, boundary = recording
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[:boundary])  # as a writer killed after the first flush
    rows, _ = _imu_rows(McapReader(cut, recover=True).stream())
    _assert_values(rows, block, N // 2)


def test_rerun_cli_converts_the_recording(recording, tmp_path: Path) -> None:
    # `python -m rerun` is the `rerun` binary of the installed rerun-sdk (also inside a venv).
    path, block, _ = recording
    out = tmp_path / "session.rrd"
    result = subprocess.run(
        [sys.executable, "-m", "rerun", "mcap", "convert", str(path), "-o", str(out)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 0, result.stderr
    rows, _ = _imu_rows(RrdReader(str(out)).stream())
    _assert_values(rows, block, N)


def test_the_viewer_s_walk_table_gives_the_two_foot_figures_at_the_end(tmp_path):
    """Two feet (gaitmap's real walk): the session's walk table ends with the walk's step and
    support times, which were only in the report JSON."""
    from shimmerlive.cli import main
    from shimmerlive.sinks.rerun import paths as P
    from tests.paths import GAITMAP_DIR
    from tests.rrd_helpers import column

    rrd = tmp_path / "two.rrd"
    csv_in = str(GAITMAP_DIR / "imu_sample.csv")
    args = ["process", csv_in, "--rate", "204.8", "--placement", "foot", "--save", str(rrd)]
    assert main([*args, "--quiet"]) == 0
    last = column(rrd, P.WALK_TABLE, "TextDocument:text")[-1][0]
    assert "**Both feet**" in last and "step time left→right 0.5" in last
    both = last.split("**Both feet**")[1]
    assert "both feet," not in both  # under its heading a line starts with the walk's label
