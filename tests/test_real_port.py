"""A unit on a real port analysed like the emulated session of the same walk: `emulate --link`
serves the demo walk on a pty as a Shimmer3 would, `live --port … --placement ankle` sets it up
for gait, and the strides equal those of `live --simulate demo` within 1 cm each."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import numpy as np

from shimmerlive.cli import main


def test_a_port_with_placement_and_gait_setup_gives_the_simulated_session_s_strides(
    tmp_path, capsys
):
    link = tmp_path / "right.pty"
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
        port_report = tmp_path / "port.json"
        code = main(
            ["live", "--port", f"right={link}", "--placement", "ankle", "--headless",
             "--duration", "54", "--report", str(port_report)]
        )  # fmt: skip
        assert code == 0, capsys.readouterr().err
    finally:
        emu.terminate()
        emu.communicate(timeout=30)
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
