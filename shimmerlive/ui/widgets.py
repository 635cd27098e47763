"""The panel's small widgets. Each shows what it is given and emits what the operator asks for;
none of them holds a session or talks to the engine (see :mod:`shimmerlive.ui.bridge`)."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

from shimmerlive.pipeline.live import StillCheck
from shimmerlive.records import CalibrationChange, Label
from shimmerlive.ui.bridge import PanelStatus
from shimmerlive.ui.qt import Qt, QtWidgets, Signal

SIMULATED = "simulated"
RATES_HZ = (51.2, 102.4, 128.0, 204.8, 256.0, 512.0, 1024.0)
PROTOCOL_PPM = (70, 85, 100)


class ConnectionBox(QtWidgets.QGroupBox):
    """Where the data comes from: a serial port (likely Shimmers marked ★) or a simulated unit
    serving a scenario, and the sampling rate to set."""

    def __init__(
        self,
        *,
        scenarios: Sequence[str] = ("demo", "thesis"),
        parent: QtWidgets.QWidget | None = None,
    ) -> None:
        super().__init__("Connection", parent)
        self.source = QtWidgets.QComboBox()
        self.source.setMinimumContentsLength(22)
        self.refresh_button = QtWidgets.QPushButton("Refresh")
        self.refresh_button.setToolTip("list the serial ports again")
        self.scenario = QtWidgets.QComboBox()
        self.scenario.setEditable(True)
        self.scenario.addItems(list(scenarios))
        self.scenario.setToolTip("scenario name or a scenario .toml file")
        self.speed = QtWidgets.QDoubleSpinBox()
        self.speed.setRange(0.1, 100.0)
        self.speed.setValue(1.0)
        self.speed.setSuffix(" ×")
        self.speed.setToolTip("emulated time per real time")
        self.rate = QtWidgets.QComboBox()
        self.rate.addItem("as configured on the unit", None)
        for r in RATES_HZ:
            self.rate.addItem(f"{r:g} Hz", r)
        self.device_label = QtWidgets.QLineEdit("right")
        self.device_label.setToolTip("the unit's label in records (e.g. right, left)")
        self.viewer = QtWidgets.QCheckBox("Open the Rerun viewer")

        src_row = QtWidgets.QHBoxLayout()
        src_row.addWidget(self.source, 1)
        src_row.addWidget(self.refresh_button)
        sim_row = QtWidgets.QHBoxLayout()
        sim_row.addWidget(self.scenario, 1)
        sim_row.addWidget(QtWidgets.QLabel("speed"))
        sim_row.addWidget(self.speed)
        form = QtWidgets.QFormLayout(self)
        form.addRow("Unit", src_row)
        form.addRow("Label", self.device_label)
        form.addRow("Scenario", sim_row)
        form.addRow("Rate", self.rate)
        form.addRow("", self.viewer)
        self.source.currentIndexChanged.connect(self._source_changed)
        self.set_ports([])

    def set_ports(self, ports: Sequence[object]) -> None:
        """Fill the unit list from :func:`~shimmerlive.device.transport.list_ports` entries
        (likely Shimmers first, marked ★), then the simulated unit."""
        current = self.source.currentData()
        self.source.blockSignals(True)
        self.source.clear()
        for p in ports:
            device = str(getattr(p, "device", p))
            likely = bool(getattr(p, "likely_shimmer", False))
            desc = str(getattr(p, "description", "") or getattr(p, "kind", ""))
            text = f"{'★ ' if likely else ''}{device}" + (f" — {desc}" if desc else "")
            self.source.addItem(text, device)
        self.source.addItem("Simulated unit (emulated Shimmer3)", SIMULATED)
        index = self.source.findData(current) if current is not None else -1
        self.source.setCurrentIndex(index if index >= 0 else 0)
        self.source.blockSignals(False)
        self._source_changed()

    def refresh(self, list_ports: Callable[[], Sequence[object]]) -> None:
        self.set_ports(list_ports())

    def select_port(self, port: str) -> None:
        """Choose ``port`` (added to the list when it is not there, e.g. a pty)."""
        index = self.source.findData(port)
        if index < 0:
            self.source.insertItem(0, port, port)
            index = 0
        self.source.setCurrentIndex(index)

    def select_simulated(self, scenario: str, speed: float = 1.0) -> None:
        self.source.setCurrentIndex(self.source.findData(SIMULATED))
        self.scenario.setCurrentText(scenario)
        self.speed.setValue(speed)

    @property
    def simulated(self) -> bool:
        return self.source.currentData() == SIMULATED

    def port(self) -> str | None:
        data = self.source.currentData()
        return None if data in (None, SIMULATED) else str(data)

    def rate_hz(self) -> float | None:
        data = self.rate.currentData()
        return None if data is None else float(data)

    def _source_changed(self) -> None:
        sim = self.simulated
        self.scenario.setEnabled(sim)
        self.speed.setEnabled(sim)
        self.device_label.setEnabled(not sim)


class RecordingBox(QtWidgets.QGroupBox):
    """Record the next streaming run to an MCAP file (chosen before the start); shows the
    file's size while it grows."""

    def __init__(self, parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__("Recording", parent)
        self.enabled = QtWidgets.QCheckBox("Record the run to")
        self.enabled.setChecked(True)
        self.path_edit = QtWidgets.QLineEdit("session.mcap")
        self.browse_button = QtWidgets.QPushButton("Browse…")
        self.size_label = QtWidgets.QLabel("not recording")
        row = QtWidgets.QHBoxLayout()
        row.addWidget(self.enabled)
        row.addWidget(self.path_edit, 1)
        row.addWidget(self.browse_button)
        col = QtWidgets.QVBoxLayout(self)
        col.addLayout(row)
        col.addWidget(self.size_label)
        self.browse_button.clicked.connect(self._browse)
        self.enabled.toggled.connect(self.path_edit.setEnabled)

    def path(self) -> str | None:
        text = self.path_edit.text().strip()
        return text if self.enabled.isChecked() and text else None

    def set_path(self, path: str | None) -> None:
        self.enabled.setChecked(path is not None)
        if path is not None:
            self.path_edit.setText(path)

    def set_locked(self, locked: bool) -> None:
        """While streaming the recording's file cannot change."""
        self.enabled.setEnabled(not locked)
        self.path_edit.setEnabled(not locked and self.enabled.isChecked())
        self.browse_button.setEnabled(not locked)

    def show_size(self, path: str | None, size_bytes: int | None, *, running: bool) -> None:
        if path is None:
            self.size_label.setText("not recording")
        elif size_bytes is None:
            self.size_label.setText(f"{path}: not written yet")
        else:
            verb = "recording" if running else "recorded"
            self.size_label.setText(f"{verb} {path}: {format_bytes(size_bytes)}")

    def _browse(self) -> None:
        path, _ = QtWidgets.QFileDialog.getSaveFileName(
            self, "Record to", self.path_edit.text(), "MCAP recordings (*.mcap)"
        )
        if path:
            if not path.endswith(".mcap"):
                path += ".mcap"
            self.path_edit.setText(path)
            self.enabled.setChecked(True)


class LabelBox(QtWidgets.QGroupBox):
    """Session labels: free text, or the protocol's quick labels (baseline; walks at 70, 85
    and 100 ppm, numbered); shows the label in force."""

    label_requested = Signal(str)

    def __init__(self, parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__("Session labels", parent)
        self.text = QtWidgets.QLineEdit()
        self.text.setPlaceholderText("label text, e.g. walk 85 ppm #2")
        self.set_button = QtWidgets.QPushButton("Set")
        self.baseline_button = QtWidgets.QPushButton("baseline")
        self.walk_buttons: dict[int, QtWidgets.QPushButton] = {}
        self.counts: dict[int, int] = dict.fromkeys(PROTOCOL_PPM, 0)
        self.in_force = QtWidgets.QLabel("no label in force")
        self.in_force.setTextInteractionFlags(Qt.TextInteractionFlag.TextSelectableByMouse)
        font = self.in_force.font()
        font.setBold(True)
        self.in_force.setFont(font)
        row = QtWidgets.QHBoxLayout()
        row.addWidget(self.text, 1)
        row.addWidget(self.set_button)
        quick = QtWidgets.QHBoxLayout()
        quick.addWidget(self.baseline_button)
        for ppm in PROTOCOL_PPM:
            b = QtWidgets.QPushButton()
            b.clicked.connect(lambda _=False, p=ppm: self._walk(p))
            self.walk_buttons[ppm] = b
            quick.addWidget(b)
        col = QtWidgets.QVBoxLayout(self)
        col.addLayout(row)
        col.addLayout(quick)
        col.addWidget(self.in_force)
        self.set_button.clicked.connect(self._set_text)
        self.text.returnPressed.connect(self._set_text)
        self.baseline_button.clicked.connect(lambda: self.label_requested.emit("baseline"))
        self._update_buttons()

    def next_walk_label(self, ppm: int) -> str:
        return f"walk {ppm} ppm #{self.counts[ppm] + 1}"

    def show_label(self, label: Label | None) -> None:
        if label is None:
            self.in_force.setText("no label in force")
        else:
            self.in_force.setText(f"in force: {label.text}  (since {label.start_s:.1f} s)")

    def _walk(self, ppm: int) -> None:
        text = self.next_walk_label(ppm)
        self.counts[ppm] += 1
        self._update_buttons()
        self.label_requested.emit(text)

    def _set_text(self) -> None:
        text = self.text.text().strip()
        if text:
            self.label_requested.emit(text)
            self.text.clear()

    def _update_buttons(self) -> None:
        for ppm, b in self.walk_buttons.items():
            b.setText(self.next_walk_label(ppm))


class CalibrationBox(QtWidgets.QGroupBox):
    """The standing baseline check: with the unit still, measure the gyro offset and |g| over
    the last seconds; when still, the offset can be recorded in the session."""

    check_requested = Signal()
    record_requested = Signal(object)  # StillCheck

    def __init__(self, parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__("Calibration: standing baseline", parent)
        self.hint = QtWidgets.QLabel("Keep the unit still, then measure (last 2 s).")
        self.check_button = QtWidgets.QPushButton("Measure gyro offset")
        self.record_button = QtWidgets.QPushButton("Record offset in session")
        self.record_button.setEnabled(False)
        self.result = QtWidgets.QLabel("")
        self.result.setWordWrap(True)
        self.result.setTextFormat(Qt.TextFormat.RichText)
        self.checks: dict[str, StillCheck] = {}
        row = QtWidgets.QHBoxLayout()
        row.addWidget(self.check_button)
        row.addWidget(self.record_button)
        col = QtWidgets.QVBoxLayout(self)
        col.addWidget(self.hint)
        col.addLayout(row)
        col.addWidget(self.result)
        self.check_button.clicked.connect(self.check_requested.emit)
        self.record_button.clicked.connect(self._record)

    def show_checks(self, checks: dict[str, StillCheck]) -> None:
        self.checks = dict(checks)
        lines = []
        for c in checks.values():
            bx, by, bz = c.gyro_bias_dps
            verdict = (
                '<span style="color:#1e7b34">still ✓</span>'
                if c.still
                else f'<span style="color:#b00020">not still: {c.reason}</span>'
            )
            lines.append(
                f"<b>{c.device}</b>: gyro offset {bx:+.2f} {by:+.2f} {bz:+.2f} deg/s "
                f"(noise {c.gyro_noise_dps:.2f}), |g| {c.accel_norm_mps2:.2f} m/s² — {verdict}"
            )
        self.result.setText("<br>".join(lines) or "no unit")
        self.record_button.setEnabled(any(c.still for c in checks.values()))

    def show_recorded(self, change: CalibrationChange) -> None:
        self.result.setText(
            self.result.text() + f"<br>recorded for {change.device} at {change.t_s:.1f} s"
        )

    def set_streaming(self, streaming: bool) -> None:
        self.check_button.setEnabled(streaming)
        if not streaming:
            self.record_button.setEnabled(False)

    def _record(self) -> None:
        for c in self.checks.values():
            if c.still:
                self.record_requested.emit(c)
        self.record_button.setEnabled(False)


STATUS_ROWS = (
    "samples",
    "lost samples",
    "gaps / reconnections",
    "battery",
    "strides",
    "last stride length",
    "last stride velocity",
    "step frequency",
    "sensor time",
)


class StatusTable(QtWidgets.QTableWidget):
    """One column per unit, one row per figure."""

    def __init__(self, parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__(len(STATUS_ROWS), 0, parent)
        self.setVerticalHeaderLabels(list(STATUS_ROWS))
        self.setEditTriggers(QtWidgets.QAbstractItemView.EditTrigger.NoEditTriggers)
        self.setSelectionMode(QtWidgets.QAbstractItemView.SelectionMode.NoSelection)
        self.horizontalHeader().setSectionResizeMode(QtWidgets.QHeaderView.ResizeMode.Stretch)
        self.verticalHeader().setSectionResizeMode(
            QtWidgets.QHeaderView.ResizeMode.ResizeToContents
        )
        self.setVerticalScrollBarPolicy(Qt.ScrollBarPolicy.ScrollBarAlwaysOff)
        self.setHorizontalScrollBarPolicy(Qt.ScrollBarPolicy.ScrollBarAlwaysOff)
        self.setSizePolicy(
            QtWidgets.QSizePolicy.Policy.Expanding, QtWidgets.QSizePolicy.Policy.Fixed
        )
        self._fit_height()

    def _fit_height(self) -> None:
        """As tall as its rows: no empty space below the figures."""
        rows = sum(self.verticalHeader().sectionSize(r) for r in range(self.rowCount()))
        self.setFixedHeight(
            rows + self.horizontalHeader().sizeHint().height() + 2 * self.frameWidth()
        )

    def value(self, row: str, device: str) -> str:
        """The shown text of ``row`` for ``device`` (for tests and screen readers)."""
        col = [self.horizontalHeaderItem(c).text() for c in range(self.columnCount())]
        item = self.item(STATUS_ROWS.index(row), col.index(device))
        return item.text() if item is not None else ""

    def show_status(self, snap: PanelStatus) -> None:
        devices = [d.device for d in snap.devices] or sorted(snap.status.samples)
        if self.columnCount() != len(devices):
            self.setColumnCount(len(devices))
            self._fit_height()
        names = {d.device: d for d in snap.devices}
        headers = []
        for d in devices:
            info = names.get(d)
            rate = f" · {info.sample_rate_hz:g} Hz" if info and info.sample_rate_hz else ""
            headers.append(f"{d}{rate}")
        self.setHorizontalHeaderLabels([d for d in devices])
        for c, d in enumerate(devices):
            self.horizontalHeaderItem(c).setToolTip(headers[c])
            for r, text in enumerate(device_figures(snap, d)):
                item = self.item(r, c)
                if item is None:
                    item = QtWidgets.QTableWidgetItem()
                    item.setTextAlignment(
                        Qt.AlignmentFlag.AlignRight | Qt.AlignmentFlag.AlignVCenter
                    )
                    self.setItem(r, c, item)
                item.setText(text)


def device_figures(snap: PanelStatus, device: str) -> list[str]:
    """The texts of :data:`STATUS_ROWS` for one device (pure, tested without widgets)."""
    s = snap.status
    stride = s.last_stride.get(device)
    battery = s.battery_mv.get(device)
    t = s.last_t_s.get(device)
    reconnects = s.reconnects.get(device, 0)
    gaps = s.gaps.get(device, 0)

    def num(v: float, fmt: str) -> str:
        return "—" if v is None or not math.isfinite(v) else format(v, fmt)

    return [
        f"{s.samples.get(device, 0):,}",
        f"{s.lost_samples.get(device, 0):,}",
        f"{gaps} / {reconnects}",
        "—" if battery is None else f"{battery / 1000:.2f} V",
        f"{s.strides.get(device, 0)}",
        "—" if stride is None else num(stride.length_m, ".2f") + " m",
        "—" if stride is None else num(stride.velocity_mps, ".2f") + " m/s",
        "—" if stride is None else num(stride.cadence_ppm, ".0f") + " steps/min",
        "—" if t is None else format_duration(t),
    ]


def format_bytes(n: int) -> str:
    if n < 1024:
        return f"{n} B"
    if n < 1024 * 1024:
        return f"{n / 1024:.1f} kB"
    return f"{n / 1024 / 1024:.1f} MB"


def format_duration(seconds: float) -> str:
    m, s = divmod(max(seconds, 0.0), 60.0)
    return f"{int(m)}:{s:04.1f}"
