"""Pictures of the panel running the `thesis` protocol, for docs/panel.md and the user guide.

An emulated unit serves the simulator's `thesis` scenario at 8× real time; the script presses
Next (space) as an operator would — 2 s before each walk starts and 2 s after it ends — and saves

- docs/img/panel-protocol.png: mid-protocol, during the fourth walk (rows of the first three);
- docs/img/panel-walks.png: after the run, every walk's row and verdict.

Run: QT_QPA_PLATFORM=offscreen .venv/bin/python scripts/panel_screenshots.py [OUT_DIR]
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")

from shimmerlive.cockpit.session_record import SessionRecord
from shimmerlive.sim import load_scenario, simulate
from shimmerlive.ui.panel import ControlPanel
from shimmerlive.ui.qt import QtCore, QtWidgets
from shimmerlive.ui.session import SessionChoice

SPEED = 8.0


def main() -> int:
    out = Path(sys.argv[1] if len(sys.argv) > 1 else "docs/img")
    truth = simulate(load_scenario("thesis")).truth
    app = QtWidgets.QApplication.instance() or QtWidgets.QApplication(["shimmerlive"])
    work = Path(tempfile.mkdtemp(prefix="shimmerlive-shots-"))
    panel = ControlPanel(
        base=SessionChoice(record_path=str(work / "session.mcap")),
        list_ports=lambda: [],
        interval_ms=100,
        session=SessionRecord(subject="S01", operator="MR", notes="indoor corridor, trainers"),
        protocol="thesis",
        auto_name=True,
    )
    width = max(1500, panel.sizeHint().width())  # the panes' width: no scroll bar in the shot
    panel.resize(width, 940)
    panel.show()
    panel.connection.select_simulated("thesis", speed=SPEED)

    def sensor_time() -> float:
        snap = panel.controller.last_status
        return max(snap.status.last_t_s.values(), default=0.0) if snap else 0.0

    def wait(cond, timeout_s: float = 120.0) -> None:
        end = time.monotonic() + timeout_s
        while not cond():
            if time.monotonic() > end:
                raise TimeoutError("the panel did not get there in time")
            app.processEvents(QtCore.QEventLoop.ProcessEventsFlag.AllEvents, 50)

    panel.start()
    wait(lambda: panel.controller.state == "streaming")
    panel.protocol.next()  # the first baseline
    for i, w in enumerate(truth.walks):
        wait(lambda w=w: sensor_time() >= w.start_s - 2.0)
        panel.protocol.next()
        if i == 3:
            wait(lambda w=w: sensor_time() >= (w.start_s + w.end_s) / 2)
            panel.grab().save(str(out / "panel-protocol.png"))
        wait(lambda w=w: sensor_time() >= w.end_s + 2.0)
        panel.protocol.next()
    wait(lambda: panel.controller.state == "idle", 180.0)
    panel.resize(width, 1180)  # room for all nine rows
    app.processEvents()
    panel.grab().save(str(out / "panel-walks.png"))
    rows = [(s.label, s.verdict, s.reasons) for s in panel.summaries]
    panel.close()
    for row in rows:
        print(*row)  # noqa: T201
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
