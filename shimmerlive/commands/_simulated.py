"""Writing the recording a live session of a simulated scenario would have written.

The simulator gives physical sensor signals; the device layer turns them into the exact bytes a
Shimmer3 (or the emulator) sends; the recorder stores those bytes with host receive times, the
device configuration, the calibrated channel decoded from the same bytes, and the scenario's
walk labels — the same record types a live session stores.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from shimmerlive.records import DeviceInfo, RawChunk
from shimmerlive.sources.emulated import unit_for_scenario

#: host time of the first simulated sample (2026-01-01T00:00:00Z): fixed, so a seed reproduces
#: a recording byte for byte
SIM_EPOCH_NS = 1_767_225_600 * 1_000_000_000
#: the host reads the serial port in reads of about this many milliseconds of data
READ_INTERVAL_S = 0.02
#: time between the handshake's commands and answers before streaming starts
HANDSHAKE_STEP_NS = 20_000_000
#: Bluetooth + USB latency between the device clock and the host's receive time
LINK_LATENCY_S = 0.015


@dataclass
class SimulatedSession:
    result: Any  # shimmerlive.sim.SimResult
    info: DeviceInfo
    truth: dict[str, Any]


def write_simulated_recording(
    scenario_name: str,
    out_path: str,
    *,
    seed: int | None = None,
    rate_hz: float | None = None,
    truth_path: str | None = None,
    device_label: str | None = None,
    overwrite: bool = False,
    side: str | None = None,
) -> SimulatedSession:
    """Simulate ``scenario_name`` (built-in name or TOML path) and write ``out_path`` (.mcap)."""
    from shimmerlive.compose import KNOWN_PATH_KEY, known_path_text
    from shimmerlive.device.firmware import session_handshake
    from shimmerlive.device.unit import StreamDecoder, encode_packets
    from shimmerlive.errors import OutputError, RecordingWriteError
    from shimmerlive.files import PendingFile, describe_os_error, write_atomically
    from shimmerlive.pipeline.run import check_outputs
    from shimmerlive.sim import load_scenario, simulate
    from shimmerlive.sim.truth import known_path_of, walk_labels
    from shimmerlive.sinks.mcap_recorder import McapRecorder
    from shimmerlive.sinks.recorder_sink import SalvageableFile

    check_outputs([p for p in (out_path, truth_path) if p], overwrite=overwrite)
    scenario = load_scenario(scenario_name)
    if side:
        from shimmerlive.sim.scenario import with_side

        scenario = with_side(scenario, side)
    res = simulate(scenario, seed=seed, rate_hz=rate_hz)
    sensor = scenario.sensor
    unit = unit_for_scenario(scenario, res.sample_rate_hz)
    label = device_label or sensor.side or "device"
    info = unit.device_info(label, placement=sensor.placement, side=sensor.side)
    packets = encode_packets(unit, res.ticks, res.channels)
    truth = res.truth.to_json()

    t_s = np.asarray(res.t_s, dtype=float)
    t0 = float(t_s[0])
    per_read = max(1, round(READ_INTERVAL_S * res.sample_rate_hz))
    metadata = {
        "scenario": str(scenario_name),
        "seed": str(res.seed),
        "simulated": "true",
        # the walked path, for the map and the path figures of `process`
        KNOWN_PATH_KEY: known_path_text(known_path_of(truth)),
    }
    decoder = StreamDecoder(info)
    sim_clock = [0.0]  # flushes follow simulated time, so a seed gives the same file bytes
    pending = PendingFile(out_path)
    try:
        target = SalvageableFile(pending.file, out_path)
        with McapRecorder(
            target,  # type: ignore[arg-type]
            metadata=metadata,
            background_flush=False,
            clock=lambda: sim_clock[0],
        ) as rec:
            rec.add_device(info)
            # the session's handshake first (initialise, start streaming), as a live session records
            handshake = session_handshake(unit)
            for i, (direction, data) in enumerate(handshake):
                host_ns = SIM_EPOCH_NS - (len(handshake) - i) * HANDSHAKE_STEP_NS
                rec.write_raw(RawChunk(label, host_ns, data, direction))  # type: ignore[arg-type]
                if direction == "tx":
                    decoder.feed_tx(data)
                else:
                    decoder.feed(data)
            labels = walk_labels(truth, SIM_EPOCH_NS)
            next_label = 0
            undecoded: list[bytes] = []  # decoded in ~1 s batches: same samples, far fewer calls
            per_decode = max(per_read, round(res.sample_rate_hz))
            for start in range(0, len(packets), per_read):
                stop = min(start + per_read, len(packets))
                host_ns = SIM_EPOCH_NS + round((t_s[stop - 1] - t0 + LINK_LATENCY_S) * 1e9)
                sim_clock[0] = float(t_s[stop - 1] - t0)
                data = packets[start:stop].tobytes()
                rec.write_raw(RawChunk(label, host_ns, data))
                undecoded.append(data)
                if len(undecoded) * per_read >= per_decode or stop == len(packets):
                    for block in decoder.feed(b"".join(undecoded)):
                        rec.write_samples(block)
                    undecoded.clear()
                while next_label < len(labels) and labels[next_label].start_s <= t_s[stop - 1] - t0:
                    lab = labels[next_label]
                    rec.write_label(
                        replace(lab, host_time_ns=SIM_EPOCH_NS + int(lab.start_s * 1e9))
                    )
                    next_label += 1
            for block in decoder.flush():
                rec.write_samples(block)
    except RecordingWriteError as exc:  # a full disk: the part file goes, nothing is kept
        pending.discard()
        raise OutputError(
            f"cannot write {out_path}: {exc.reason}; nothing was written to it"
        ) from None
    except BaseException:
        pending.discard()
        raise
    if rec.error is not None:
        pending.discard()
        reason = getattr(rec.error, "reason", str(rec.error))
        raise OutputError(f"cannot write {out_path}: {reason}; nothing was written to it")
    try:  # a full disk often shows only here, at the flush
        pending.commit()
    except OutputError as exc:
        pending.discard()
        raise OutputError(f"{exc}; nothing was written to it") from None
    if truth_path:
        try:
            with write_atomically(truth_path) as f:
                f.write(json.dumps(truth, indent=1) + "\n")
        except OutputError as exc:  # at the flush
            raise OutputError(
                f"{exc}; nothing was written to it (the recording {out_path} was written)"
            ) from None
        except OSError as exc:
            raise OutputError(
                f"cannot write {truth_path}: {describe_os_error(exc)}; "
                f"nothing was written to it (the recording {out_path} was written)"
            ) from None
    return SimulatedSession(result=res, info=info, truth=truth)
