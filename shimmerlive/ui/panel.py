"""The control panel: connection, start/stop, recording, standing-baseline calibration, session
labels and per-unit status. It wires the widgets to a :class:`SessionController` and nothing
more: every engine call goes through the controller."""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import replace

from shimmerlive.records import Label
from shimmerlive.ui.bridge import (
    CONNECTING,
    IDLE,
    STOPPING,
    STREAMING,
    PanelStatus,
    SessionController,
)
from shimmerlive.ui.qt import QtGui, QtWidgets
from shimmerlive.ui.session import SessionChoice, SessionFactory, next_free_path, open_session
from shimmerlive.ui.widgets import (
    CalibrationBox,
    ConnectionBox,
    LabelBox,
    RecordingBox,
    StatusTable,
    format_duration,
)

logger = logging.getLogger(__name__)

_STATE_TEXT = {
    IDLE: "not streaming",
    CONNECTING: "connecting…",
    STREAMING: "streaming",
    STOPPING: "stopping: finishing the analysis and closing the files…",
}


class ControlPanel(QtWidgets.QWidget):
    """The panel window. ``base`` is the choice the widgets start from (and whose options the
    widgets do not show — Rerun file, report, preset — are kept from); ``list_ports`` fills
    the unit list."""

    def __init__(
        self,
        *,
        factory: SessionFactory = open_session,
        base: SessionChoice | None = None,
        list_ports: Callable[[], Sequence[object]] | None = None,
        interval_ms: int = 200,
        parent: QtWidgets.QWidget | None = None,
    ) -> None:
        super().__init__(parent)  # type: ignore[arg-type]  # PyQt6 stub quirk
        self.setWindowTitle("shimmerlive — control panel")
        self.base = base or SessionChoice()
        self._list_ports = list_ports
        self.controller = SessionController(factory, interval_ms=interval_ms, parent=self)
        self.connection = ConnectionBox()
        self.recording = RecordingBox()
        self.calibration = CalibrationBox()
        self.labels = LabelBox()
        self.status_table = StatusTable()
        self.start_button = QtWidgets.QPushButton("Start streaming")
        self.stop_button = QtWidgets.QPushButton("Stop")
        self.state_label = QtWidgets.QLabel(_STATE_TEXT[IDLE])
        self.message = QtWidgets.QLabel("")
        self.message.setWordWrap(True)
        self.message.setStyleSheet("color: #b00020; font-weight: bold;")
        self._ran = False
        self._layout()
        self._wire()
        self.refresh_ports()
        self._apply_base(self.base)
        self._state_changed(IDLE)

    # -- building ---------------------------------------------------------------------------

    def _layout(self) -> None:
        self.start_button.setDefault(True)
        style = self.style()
        if style is not None:
            pixmap = QtWidgets.QStyle.StandardPixmap
            self.start_button.setIcon(style.standardIcon(pixmap.SP_MediaPlay))
            self.stop_button.setIcon(style.standardIcon(pixmap.SP_MediaStop))
        run_row = QtWidgets.QHBoxLayout()
        run_row.addWidget(self.start_button)
        run_row.addWidget(self.stop_button)
        run_row.addWidget(self.state_label, 1)
        left = QtWidgets.QVBoxLayout()
        left.addWidget(self.connection)
        left.addWidget(self.recording)
        left.addLayout(run_row)
        left.addWidget(self.labels)
        left.addStretch(1)
        right = QtWidgets.QVBoxLayout()
        status_box = QtWidgets.QGroupBox("Status per unit")
        QtWidgets.QVBoxLayout(status_box).addWidget(self.status_table)
        right.addWidget(status_box)
        right.addWidget(self.calibration)
        right.addStretch(1)
        top = QtWidgets.QHBoxLayout()
        top.addLayout(left, 3)
        top.addLayout(right, 2)
        outer = QtWidgets.QVBoxLayout(self)
        outer.addLayout(top, 1)
        outer.addWidget(self.message)

    def _wire(self) -> None:
        c = self.controller
        self.start_button.clicked.connect(self.start)
        self.stop_button.clicked.connect(c.stop)
        self.connection.refresh_button.clicked.connect(self.refresh_ports)
        self.labels.label_requested.connect(c.add_label)
        self.calibration.check_requested.connect(c.check_still)
        self.calibration.record_requested.connect(c.record_calibration)
        c.state_changed.connect(self._state_changed)
        c.status_updated.connect(self._show_status)
        c.error.connect(self.show_error)
        c.label_changed.connect(self._show_label)
        c.still_checked.connect(self.calibration.show_checks)
        c.calibration_recorded.connect(self.calibration.show_recorded)
        c.finished.connect(self._finished)

    def _apply_base(self, base: SessionChoice) -> None:
        if base.simulate:
            self.connection.select_simulated(base.simulate, base.speed)
        elif base.ports:
            self.connection.select_ports(base.ports)
        if base.rate_hz is not None:
            i = self.connection.rate.findData(base.rate_hz)
            if i >= 0:
                self.connection.rate.setCurrentIndex(i)
        self.connection.viewer.setChecked(base.viewer)
        self.recording.set_path(base.record_path)
        if base.record_path is None:
            self.recording.path_edit.setText("session.mcap")
        if base.labels:
            self.labels.show_label(base.labels[-1])

    # -- commands -----------------------------------------------------------------------------

    def refresh_ports(self) -> None:
        if self._list_ports is None:
            return
        try:
            self.connection.refresh(self._list_ports)
        except Exception as exc:  # listing ports must never take the panel down
            self.show_error(f"cannot list serial ports: {exc}")

    def choice(self) -> SessionChoice:
        """The run the widgets describe (on top of ``base``)."""
        conn = self.connection
        b = self.base
        ports: tuple[tuple[str, str], ...] = ()
        simulate: str | None = None
        if conn.simulated:
            simulate = conn.scenario.currentText().strip() or "demo"
        else:
            ports = tuple(conn.units())
        return replace(
            b,
            ports=ports,
            simulate=simulate,
            speed=conn.speed.value(),
            rate_hz=conn.rate_hz(),
            record_path=self.recording.path(),
            viewer=conn.viewer.isChecked(),
        )

    def start(self) -> None:
        self.message.clear()
        choice = self.choice()
        try:
            choice.validate()
            choice.check_outputs()
        except Exception as exc:
            self.show_error(str(exc))
            return
        self.controller.start(choice)

    def show_error(self, text: str) -> None:
        logger.info("panel: %s", text)
        self.message.setText(text)

    # -- shown state --------------------------------------------------------------------------

    def _state_changed(self, state: str) -> None:
        idle = state == IDLE
        path = self.recording.path()
        if idle and self._ran:
            # one set of files per run: fresh names rather than overwriting the last run's
            if path is not None:
                self.recording.path_edit.setText(next_free_path(path))
            b = self.base
            self.base = replace(
                b,
                rrd_path=b.rrd_path and next_free_path(b.rrd_path),
                report_path=b.report_path and next_free_path(b.report_path),
                csv_path=b.csv_path and next_free_path(b.csv_path),
                truth_path=b.truth_path and next_free_path(b.truth_path),
            )
        self._ran = not idle
        self.start_button.setEnabled(idle)
        self.stop_button.setEnabled(state == STREAMING)
        self.connection.setEnabled(idle)
        self.recording.set_locked(not idle)
        self.calibration.set_streaming(state == STREAMING)
        self.state_label.setText(_STATE_TEXT.get(state, state))

    def _show_status(self, snap: PanelStatus) -> None:
        self.status_table.show_status(snap)
        running = snap.state in (STREAMING, STOPPING)
        self.recording.show_size(snap.record_path, snap.record_bytes, running=running)
        if snap.state == STREAMING:
            t = max(snap.status.last_t_s.values(), default=0.0)
            self.state_label.setText(f"streaming · {format_duration(t)} of sensor time")
        if snap.sink_errors:
            self.show_error("; ".join(snap.sink_errors))
        if snap.label is not None:
            self.labels.show_label(snap.label)

    def _show_label(self, label: Label) -> None:
        self.labels.show_label(label)

    def _finished(self, results: object) -> None:
        n = sum(len(r.strides) for r in results) if isinstance(results, list) else 0
        self.state_label.setText(f"finished: {n} strides; files closed")

    # -- Qt events ----------------------------------------------------------------------------

    def closeEvent(self, event: QtGui.QCloseEvent | None) -> None:
        """Closing the window stops the run and closes its files before the window goes."""
        if self.controller.state != IDLE:
            self.state_label.setText(_STATE_TEXT[STOPPING])
        self.controller.shutdown()
        super().closeEvent(event)
