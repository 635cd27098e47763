"""The control panel (PyQt6): connect, stream, record, check the standing baseline, set session
labels, watch each unit's status.

Importing this package does not import Qt; :func:`run_panel` does. Layout:
:mod:`~shimmerlive.ui.qt` (the one PyQt6 import), :mod:`~shimmerlive.ui.session` (what a run is,
no Qt), :mod:`~shimmerlive.ui.bridge` (the session → signal bridge), :mod:`~shimmerlive.ui.widgets`
and :mod:`~shimmerlive.ui.panel`.
"""

from __future__ import annotations

import os
import signal
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from shimmerlive.ui.session import SessionChoice, SessionFactory, open_session

if TYPE_CHECKING:
    from shimmerlive.algorithms import DeviceResult
    from shimmerlive.cockpit.session_record import SessionRecord
    from shimmerlive.records import WalkSummary

__all__ = [
    "PanelRun",
    "SessionChoice",
    "SessionFactory",
    "open_session",
    "run_panel",
]


@dataclass(frozen=True)
class PanelRun:
    """How the panel's last run ended: its results (``None`` when no run finished), the error
    message it showed (``None`` when none) and the matching CLI exit code (0; 4 for a unit
    that could not be opened or was lost; 5 for an output that failed; 2 for a refused
    output; 1 for anything unexpected)."""

    results: list[DeviceResult] | None
    error: str | None = None
    exit_code: int = 0
    summaries: list[WalkSummary] = field(default_factory=list)  # the last run's walk rows
    written: list[str] = field(default_factory=list)  # the files the panel's runs left


def run_panel(
    base: SessionChoice | None = None,
    *,
    session_factory: SessionFactory | None = None,
    autostart: bool = False,
    list_ports: Callable[[], Sequence[Any]] | None = None,
    screenshot_path: str | None = None,
    screenshot_after_s: float = 8.0,
    session: SessionRecord | None = None,
    protocol: str | None = None,
    auto_name: bool = False,
    follow_scenario: bool = False,
) -> PanelRun:
    """Open the panel and run the Qt event loop until the window is closed (or Ctrl-C).

    Parameters
    ----------
    base
        What the widgets start from; options the panel does not show (Rerun file, report and
        stride table paths, preset, duration, seed, faults, scenario labels) are kept from it.
    session_factory
        Builds a session for a choice (default :func:`open_session`).
    autostart
        Start streaming ``base`` at once (``live`` and ``demo``).
    list_ports
        Lists serial ports (default :func:`shimmerlive.device.transport.list_ports`).
    screenshot_path
        Save a PNG of the panel ``screenshot_after_s`` seconds after streaming started (or
        when the run ends, if sooner), then close.
    session, protocol, auto_name, follow_scenario
        The session record and the protocol the panel starts with; ``auto_name`` names each
        run's recording after the session record, ``follow_scenario`` has the protocol follow a
        simulated unit's walks (see :class:`~shimmerlive.ui.panel.ControlPanel`).

    Returns
    -------
    PanelRun
        The results of the last run that finished (``None`` when none did) and the last
        error shown. Files of a run still streaming when the window closed are closed before
        this returns.
    """
    from shimmerlive.sinks.base import EXIT_CODES, STOP_SIGNALS, stop_signals
    from shimmerlive.ui.panel import ControlPanel
    from shimmerlive.ui.qt import QtCore, QtGui, QtWidgets

    if list_ports is None:
        from shimmerlive.device.transport import list_ports as default_list_ports

        list_ports = default_list_ports
    _quiet_qt_notes(QtCore)
    app: QtCore.QCoreApplication = QtWidgets.QApplication.instance() or QtWidgets.QApplication(
        ["shimmerlive"]
    )
    panel = ControlPanel(
        factory=session_factory or open_session,
        base=base,
        list_ports=list_ports,
        session=session,
        protocol=protocol,
        auto_name=auto_name,
        follow_scenario=follow_scenario,
    )
    size = panel.sizeHint().expandedTo(QtCore.QSize(1400, 860))
    screen = panel.screen()
    if screen is not None and screenshot_path is None:
        # on a smaller screen the window fits it and the panes scroll; a screenshot is no
        # window on a screen (offscreen Qt's screen is 800 x 800): it shows the whole panel
        size = size.boundedTo(screen.availableGeometry().size())
    panel.resize(size)
    panel.show()
    interrupted: list[int] = []

    def on_signal(signum: int, _frame: object) -> None:
        # Ctrl-C and SIGTERM end the panel as closing it does (every output written), and the
        # run in progress as interrupted or terminated: exit 130 / 143 as every command (the
        # first reason a run is given counts)
        interrupted.append(signum)
        run = panel.controller.run
        if run is not None:
            run.stop(STOP_SIGNALS.get(signum, "interrupt"))
        panel.close()

    previous = {s: signal.signal(s, on_signal) for s in stop_signals()}
    wake = QtCore.QTimer(panel)  # lets Python see Ctrl-C while Qt's loop runs
    wake.timeout.connect(lambda: None)
    wake.start(250)
    refused: list[str] = []
    shot = screenshot_path
    taken: list[bool] = []

    def grab() -> None:
        if shot is not None and not taken:
            taken.append(True)
            if panel.grab().save(shot):
                print(f"shimmerlive: wrote {shot}", file=sys.stderr)  # noqa: T201
            else:
                print(f"shimmerlive: error: could not write {shot}", file=sys.stderr)  # noqa: T201
            panel.close()

    def autostart_now() -> None:
        # --start with choices that make no run (no unit ticked, an output that exists): say
        # why on the terminal; a screenshot shows the refusal and ends the panel (it waited
        # for a run that never came)
        if not panel.start():
            refused.append(panel.message.text())
            print(f"shimmerlive: error: cannot start: {refused[-1]}", file=sys.stderr)  # noqa: T201
            grab()
            if QtGui.QGuiApplication.platformName() == "offscreen":  # no window: nobody chooses
                panel.close()

    if autostart:
        QtCore.QTimer.singleShot(0, autostart_now)
    if screenshot_path is not None:

        def on_state(state: str) -> None:
            if state == "streaming":
                QtCore.QTimer.singleShot(int(screenshot_after_s * 1000), grab)
            elif state == "idle":
                grab()  # the run ended (or failed) first: picture what it shows

        panel.controller.state_changed.connect(on_state)
        if not autostart:
            QtCore.QTimer.singleShot(int(screenshot_after_s * 1000), grab)
    try:
        app.exec()
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        panel.controller.shutdown()
    c = panel.controller
    code = c.exit_code
    if interrupted and code == 0:  # an idle panel, or a run that had ended before
        code = EXIT_CODES[STOP_SIGNALS.get(interrupted[0], "interrupt")]
    if refused and code == 0 and not c.results:  # --start made no run
        code = 2
    written = [p for p in panel.outputs if os.path.exists(p)]
    return PanelRun(c.results, c.last_error, code, list(panel.summaries), written)


#: what Qt's platform plugins say that is no problem of the panel (the offscreen and some
#: remote-display plugins cannot pass a window's size hints on: every start said so)
QT_NOISE = ("does not support propagateSizeHints",)


_HANDLERS: list[Any] = []  # the installed handler, kept alive


def _quiet_qt_notes(QtCore: Any) -> None:
    """Qt's own messages go to stderr as before, but for :data:`QT_NOISE`."""
    if _HANDLERS:
        return

    def handler(mode: Any, context: Any, message: str) -> None:
        if any(noise in message for noise in QT_NOISE):
            return
        sys.stderr.write(message + "\n")

    _HANDLERS.append(handler)
    QtCore.qInstallMessageHandler(handler)
