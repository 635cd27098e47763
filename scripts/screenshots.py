"""Screenshots of the real Rerun viewer for docs/rerun.md, saved in docs/img/.

    python scripts/screenshots.py [--only live|end|detector|two] [--out docs/img]

The viewer runs headless (no window) and draws with Vulkan; on a machine without a GPU install
Mesa's software driver (Debian: ``apt-get install mesa-vulkan-drivers``). Shots:

* ``rerun-live-midwalk.png``: ``live`` on an emulated unit walking the thesis protocol (the
  emulator at 4× real time), 65 s in — the middle of the first walk;
* ``rerun-thesis-end.png``: the 12-minute thesis recording analysed to its end, with the known
  path (what ``view FILE.mcap`` and a saved ``.rrd`` open with);
* ``rerun-detector.png``: the second tab of the same session, the stance detector's internals;
* ``rerun-two-feet.png``: gaitmap's real two-foot walk (``../shared/data/gaitmap-example``, read
  as ``process imu_sample.csv --rate 204.8`` reads it), both feet in one map and in each plot.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

SIZE = 1600  # the longer side of a shot, in pixels


def _environment() -> None:
    runtime = Path(tempfile.gettempdir()) / f"shimmerlive-xdg-{os.getuid()}"
    runtime.mkdir(mode=0o700, exist_ok=True)
    os.environ.setdefault("XDG_RUNTIME_DIR", str(runtime))
    os.environ.setdefault("RERUN_ANALYTICS", "off")


def _client(viewer):  # type: ignore[no-untyped-def]
    from rerun.experimental import ViewerClient

    deadline = time.monotonic() + 30.0
    while True:
        try:
            return ViewerClient.connect(viewer.url)
        except Exception:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.5)


def _save(client, path: Path, settle_s: float = 2.0) -> None:  # type: ignore[no-untyped-def]
    time.sleep(settle_s)  # the viewer draws what arrived
    path.write_bytes(client.take_screenshot(max_size=SIZE))
    print(f"wrote {path}")  # noqa: T201


def live_midwalk(out: Path, at_s: float = 65.0) -> None:
    from shimmerlive.compose import RunOptions, build_live_run
    from shimmerlive.sinks.rerun import RerunSink
    from shimmerlive.sinks.viewer import Viewer

    viewer = Viewer(headless=True, memory_limit="2GB")
    viewer.ensure_running()
    try:
        client = _client(viewer)
        options = RunOptions(
            simulate="thesis",
            speed=4.0,
            seed=1,
            scenario_labels=True,
            duration_s=at_s + 10.0,
            extra_sinks=(RerunSink(viewer=viewer, live=True, application="live"),),
        )
        run = build_live_run(options)
        run.start()
        try:
            while run.poll(0.1):
                if max(run.status().last_t_s.values(), default=0.0) >= at_s:
                    break
            _save(client, out / "rerun-live-midwalk.png", settle_s=0.5)
        finally:
            run.stop("user")
            run.finish()
    finally:
        viewer.terminate()


def _analyse_into(viewer, source, truth=None):  # type: ignore[no-untyped-def]
    """Analyse ``source`` to its end into the viewer, as ``view`` does; the Rerun sink."""
    from shimmerlive.compose import default_assessor
    from shimmerlive.pipeline.run import Run
    from shimmerlive.sinks.rerun import RerunSink

    sink = RerunSink(viewer=viewer, live=False, application="view")
    run = Run(
        [source], sinks=[sink], truth=truth, source_path=source.path,
        source_format=source.format, require_samples=True, assess_walk=default_assessor(),
    )  # fmt: skip
    run.run_to_end()
    return sink


def thesis_end(out: Path, detector: bool) -> None:
    import rerun as rr

    from shimmerlive.commands._simulated import write_simulated_recording
    from shimmerlive.sinks.rerun import APPLICATION_ID, default_blueprint
    from shimmerlive.sinks.viewer import Viewer
    from shimmerlive.sources.detect import open_source

    with tempfile.TemporaryDirectory() as tmp:
        rec_path = str(Path(tmp) / "thesis.mcap")
        sim = write_simulated_recording("thesis", rec_path, seed=1)
        source = open_source(rec_path)
        viewer = Viewer(headless=True, memory_limit="2GB")
        viewer.ensure_running()
        try:
            client = _client(viewer)
            sink = _analyse_into(viewer, source, sim.truth)
            _save(client, out / "rerun-thesis-end.png", settle_s=4.0)
            if detector:  # the same recording, its layout switched to the second tab
                rec = rr.RecordingStream(APPLICATION_ID, recording_id=sink.recording_id)
                rec.connect_grpc(viewer.url)
                rec.send_blueprint(default_blueprint(list(source.devices), tab=1))
                rec.flush(timeout_sec=5.0)
                _save(client, out / "rerun-detector.png", settle_s=3.0)
                rec.disconnect()
        finally:
            viewer.terminate()


def two_feet(out: Path) -> None:
    from shimmerlive.sinks.viewer import Viewer
    from shimmerlive.sources.base import InputOptions
    from shimmerlive.sources.detect import open_source
    from tests.paths import GAITMAP_CSV

    source = open_source(str(GAITMAP_CSV), InputOptions(rate_hz=204.8))
    viewer = Viewer(headless=True, memory_limit="2GB")
    viewer.ensure_running()
    try:
        client = _client(viewer)
        _analyse_into(viewer, source)
        _save(client, out / "rerun-two-feet.png", settle_s=4.0)
    finally:
        viewer.terminate()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--only", choices=("live", "end", "detector", "two"))
    p.add_argument("--out", default=str(ROOT / "docs" / "img"))
    args = p.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    _environment()
    if args.only in (None, "live"):
        live_midwalk(out)
    if args.only in (None, "end", "detector"):
        thesis_end(out, detector=args.only in (None, "detector"))
    if args.only in (None, "two"):
        two_feet(out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
