"""A unit on a real port analysed like the emulated session of the same walk: `emulate --link`
serves the demo walk on a pty as a Shimmer3 would, `live --port … --placement ankle` sets it up
for gait, and the strides equal those of `live --simulate demo` within 1 cm each."""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from shimmerlive.cli import main


@contextlib.contextmanager
def _emulated_demo(link: Path) -> Iterator[None]:
    """``emulate --scenario demo --link LINK`` at 20 × real time, while the block runs."""
    emu = subprocess.Popen(
        [sys.executable, "-m", "shimmerlive", "emulate", "--scenario", "demo", "--speed", "20",
         "--link", str(link)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env=dict(os.environ, PYTHONUNBUFFERED="1"),
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 60
        while not link.exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        yield
    finally:
        emu.terminate()
        emu.communicate(timeout=30)


def test_a_port_with_placement_and_gait_setup_gives_the_simulated_session_s_strides(
    tmp_path, capsys
):
    link = tmp_path / "right.pty"
    port_report = tmp_path / "port.json"
    with _emulated_demo(link):
        code = main(
            ["live", "--port", f"right={link}", "--placement", "ankle", "--headless",
             "--duration", "54", "--report", str(port_report)]
        )  # fmt: skip
        assert code == 0, capsys.readouterr().err
    sim_report = tmp_path / "sim.json"
    assert main(["live", "--simulate", "demo", "--speed", "20", "--headless",
                 "--report", str(sim_report)]) == 0  # fmt: skip
    port = json.loads(port_report.read_text())["devices"][0]
    sim = json.loads(sim_report.read_text())["devices"][0]
    assert port["placement"] == "ankle"
    a = np.array([[s["end_s"], s["length_m"]] for s in port["strides"]])
    b = np.array([[s["end_s"], s["length_m"]] for s in sim["strides"]])
    assert len(a) == len(b) >= 25
    np.testing.assert_allclose(a[:, 0], b[:, 0], atol=1e-6)
    assert np.abs(a[:, 1] - b[:, 1]).max() <= 0.01


def test_a_protocol_s_walk_paths_are_the_known_path_on_a_real_port_s_map(tmp_path, capsys):
    """A real session has no truth file: the protocol's walks' paths are drawn on the map, and
    the estimate starts at the path's start along its first leg (as for a simulated unit)."""
    from shimmerlive.sinks.rerun.mapframe import to_view
    from tests.rrd_helpers import column

    protocol = tmp_path / "loop.toml"
    protocol.write_text(
        'name = "loop"\n[[step]]\nkind = "walk"\nlabel = "demo walk 100 ppm"\n'
        'target_ppm = 100\npath = [["straight", 8], ["turn", 90], ["straight", 8], '
        '["turn", 180], ["straight", 8], ["turn", -90], ["straight", 8]]\n'
    )
    link, out, rec = tmp_path / "right.pty", tmp_path / "port.rrd", tmp_path / "port.mcap"
    with _emulated_demo(link):
        code = main(
            ["live", "--port", f"right={link}", "--placement", "ankle", "--headless",
             "--protocol", str(protocol), "--duration", "54", "--save", str(out),
             "--record", str(rec), "--no-metronome"]
        )  # fmt: skip
        assert code == 0, capsys.readouterr().err
    (strips,) = [s for s in column(out, "/map/truth", "LineStrips2D:strips") if s]
    corners = [[0, 0], [0, 8], [-8, 8], [0, 8], [0, 0]]
    np.testing.assert_allclose(strips[0], to_view(corners), atol=1e-6)
    # the recording keeps the protocol's known path: process draws the map the live run drew
    again = tmp_path / "again.rrd"
    assert main(["process", str(rec), "--save", str(again)]) == 0
    (recorded,) = [s for s in column(again, "/map/truth", "LineStrips2D:strips") if s]
    np.testing.assert_allclose(recorded[0], strips[0], atol=1e-9)
    segments = [
        np.asarray(s[0]) for s in column(out, "/map/right/trajectory", "LineStrips2D:strips")
    ]
    assert len(segments) >= 25
    first, last = segments[0][0], segments[-1][1]
    assert np.hypot(*first) < 1e-6  # the walk starts at the path's start
    assert np.hypot(*segments[3][1]) > 2 and abs(segments[3][1][0]) < 0.5  # up the first leg
    assert np.hypot(*last) < 1.0  # and the loop closes near it
