"""The panel's small widgets. Each shows what it is given and emits what the operator asks for;
none of them holds a session or talks to the engine (see :mod:`shimmerlive.ui.bridge`)."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

from shimmerlive.algorithms.still import StillCheck
from shimmerlive.records import CalibrationChange, Label
from shimmerlive.ui.bridge import PanelStatus
from shimmerlive.ui.qt import Qt, QtWidgets, Signal

SIMULATED = "simulated"
RATES_HZ = (51.2, 102.4, 128.0, 204.8, 256.0, 512.0, 1024.0)
PROTOCOL_PPM = (70, 85, 100)


class ConnectionBox(QtWidgets.QGroupBox):
    """Where the data comes from: one or more serial ports (likely Shimmers marked ★, each
    with its label in the records, e.g. ``left`` / ``right``) or a simulated unit serving a
    scenario; and the sampling rate to set."""

    def __init__(
        self,
        *,
        scenarios: Sequence[str] = ("demo", "thesis"),
        parent: QtWidgets.QWidget | None = None,
    ) -> None:
        super().__init__("Connection", parent)
        self.use_ports = QtWidgets.QRadioButton("Shimmer3 units on serial ports")
        self.use_simulated = QtWidgets.QRadioButton("Simulated unit (emulated Shimmer3)")
        self.use_ports.setChecked(True)
        self.ports_table = QtWidgets.QTableWidget(0, 2)
        self.ports_table.setHorizontalHeaderLabels(
            ["Port (tick to use; ★ likely Shimmer)", "Label"]
        )
        header = self.ports_table.horizontalHeader()
        assert header is not None
        header.setSectionResizeMode(0, QtWidgets.QHeaderView.ResizeMode.Stretch)
        header.setSectionResizeMode(1, QtWidgets.QHeaderView.ResizeMode.Interactive)
        self.ports_table.setColumnWidth(1, 96)
        vheader = self.ports_table.verticalHeader()
        assert vheader is not None
        vheader.setVisible(False)
        self.ports_table.setSelectionMode(QtWidgets.QAbstractItemView.SelectionMode.NoSelection)
        self.ports_table.setFixedHeight(4 * 24 + 28)
        self.ports_table.setToolTip("tick each unit to stream from; double-click a label to edit")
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
        self.viewer = QtWidgets.QCheckBox("Open the Rerun viewer")

        ports_row = QtWidgets.QHBoxLayout()
        ports_row.addWidget(self.use_ports, 1)
        ports_row.addWidget(self.refresh_button)
        sim_row = QtWidgets.QHBoxLayout()
        sim_row.addWidget(self.use_simulated)
        sim_row.addWidget(self.scenario, 1)
        sim_row.addWidget(QtWidgets.QLabel("speed"))
        sim_row.addWidget(self.speed)
        rate_row = QtWidgets.QHBoxLayout()
        rate_row.addWidget(QtWidgets.QLabel("Rate"))
        rate_row.addWidget(self.rate, 1)
        rate_row.addWidget(self.viewer)
        col = QtWidgets.QVBoxLayout(self)
        col.addLayout(ports_row)
        col.addWidget(self.ports_table)
        col.addLayout(sim_row)
        col.addLayout(rate_row)
        self.use_simulated.toggled.connect(self._source_changed)
        self._source_changed()

    # -- ports --------------------------------------------------------------------------------

    def _rows(self) -> dict[str, int]:
        out = {}
        for r in range(self.ports_table.rowCount()):
            item = self.ports_table.item(r, 0)
            if item is not None:
                out[str(item.data(Qt.ItemDataRole.UserRole))] = r
        return out

    def _add_row(self, device: str, text: str, label: str) -> int:
        r = self.ports_table.rowCount()
        self.ports_table.insertRow(r)
        port_item = QtWidgets.QTableWidgetItem(text)
        port_item.setData(Qt.ItemDataRole.UserRole, device)
        port_item.setFlags(Qt.ItemFlag.ItemIsUserCheckable | Qt.ItemFlag.ItemIsEnabled)
        port_item.setCheckState(Qt.CheckState.Unchecked)
        label_item = QtWidgets.QTableWidgetItem(label)
        label_item.setFlags(
            Qt.ItemFlag.ItemIsEditable | Qt.ItemFlag.ItemIsEnabled | Qt.ItemFlag.ItemIsSelectable
        )
        self.ports_table.setItem(r, 0, port_item)
        self.ports_table.setItem(r, 1, label_item)
        return r

    def set_ports(self, ports: Sequence[object]) -> None:
        """Show :func:`~shimmerlive.device.transport.list_ports` entries (likely Shimmers
        first, marked ★); ticks and labels of ports still present are kept."""
        kept = {}
        for device, r in self._rows().items():
            port_item, label_item = self.ports_table.item(r, 0), self.ports_table.item(r, 1)
            assert port_item is not None and label_item is not None
            kept[device] = (port_item.checkState(), label_item.text())
        self.ports_table.setRowCount(0)
        for p in ports:
            device = str(getattr(p, "device", p))
            likely = bool(getattr(p, "likely_shimmer", False))
            desc = str(getattr(p, "description", "") or getattr(p, "kind", ""))
            text = f"{'★ ' if likely else ''}{device}" + (f" — {desc}" if desc else "")
            state, label = kept.pop(device, (None, f"dev{self.ports_table.rowCount() + 1}"))
            r = self._add_row(device, text, label)
            if state is not None:
                item = self.ports_table.item(r, 0)
                assert item is not None
                item.setCheckState(state)
        for device, (state, label) in kept.items():  # chosen by hand (e.g. a pty): kept
            if state == Qt.CheckState.Checked:
                r = self._add_row(device, device, label)
                item = self.ports_table.item(r, 0)
                assert item is not None
                item.setCheckState(state)

    def refresh(self, list_ports: Callable[[], Sequence[object]]) -> None:
        self.set_ports(list_ports())

    def select_ports(self, units: Sequence[tuple[str, str]]) -> None:
        """Tick exactly these ``(label, port)`` units (ports not listed are added)."""
        self.use_ports.setChecked(True)
        wanted = {port: label for label, port in units}
        rows = self._rows()
        for port, label in wanted.items():
            if port not in rows:
                rows[port] = self._add_row(port, port, label)
        for port, r in rows.items():
            port_item, label_item = self.ports_table.item(r, 0), self.ports_table.item(r, 1)
            assert port_item is not None and label_item is not None
            on = port in wanted
            port_item.setCheckState(Qt.CheckState.Checked if on else Qt.CheckState.Unchecked)
            if on:
                label_item.setText(wanted[port])

    def units(self) -> list[tuple[str, str]]:
        """The ticked ``(label, port)`` units, in the listed order."""
        out = []
        for r in range(self.ports_table.rowCount()):
            port_item, label_item = self.ports_table.item(r, 0), self.ports_table.item(r, 1)
            if port_item is None or port_item.checkState() != Qt.CheckState.Checked:
                continue
            label = (label_item.text().strip() if label_item is not None else "") or f"dev{r + 1}"
            out.append((label, str(port_item.data(Qt.ItemDataRole.UserRole))))
        return out

    # -- simulated ----------------------------------------------------------------------------

    def select_simulated(self, scenario: str, speed: float = 1.0) -> None:
        self.use_simulated.setChecked(True)
        self.scenario.setCurrentText(scenario)
        self.speed.setValue(speed)

    @property
    def simulated(self) -> bool:
        return self.use_simulated.isChecked()

    def rate_hz(self) -> float | None:
        data = self.rate.currentData()
        return None if data is None else float(data)

    def _source_changed(self) -> None:
        sim = self.simulated
        self.scenario.setEnabled(sim)
        self.speed.setEnabled(sim)
        self.ports_table.setEnabled(not sim)
        self.refresh_button.setEnabled(not sim)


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
                f"<b>{c.device}</b> ({c.start_s:.1f}–{c.end_s:.1f} s): {verdict}<br>"
                f"gyro offset x {bx:+.2f}, y {by:+.2f}, z {bz:+.2f} deg/s "
                f"(noise {c.gyro_noise_dps:.2f})<br>|g| {c.accel_norm_mps2:.3f} m/s²"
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
        self.devices: list[str] = []
        self._headers: list[str] = []
        self.setVerticalHeaderLabels(list(STATUS_ROWS))
        self.setEditTriggers(QtWidgets.QAbstractItemView.EditTrigger.NoEditTriggers)
        self.setSelectionMode(QtWidgets.QAbstractItemView.SelectionMode.NoSelection)
        self._hheader().setSectionResizeMode(QtWidgets.QHeaderView.ResizeMode.Stretch)
        self._vheader().setSectionResizeMode(QtWidgets.QHeaderView.ResizeMode.ResizeToContents)
        self.setVerticalScrollBarPolicy(Qt.ScrollBarPolicy.ScrollBarAlwaysOff)
        self.setHorizontalScrollBarPolicy(Qt.ScrollBarPolicy.ScrollBarAlwaysOff)
        self.setSizePolicy(
            QtWidgets.QSizePolicy.Policy.Expanding, QtWidgets.QSizePolicy.Policy.Fixed
        )
        self._fit_height()

    def _hheader(self) -> QtWidgets.QHeaderView:
        header = self.horizontalHeader()
        assert header is not None
        return header

    def _vheader(self) -> QtWidgets.QHeaderView:
        header = self.verticalHeader()
        assert header is not None
        return header

    def _fit_height(self) -> None:
        """As tall as its rows: no empty space below the figures."""
        rows = sum(self._vheader().sectionSize(r) for r in range(self.rowCount()))
        self.setFixedHeight(rows + self._hheader().sizeHint().height() + 2 * self.frameWidth())

    def value(self, row: str, device: str) -> str:
        """The shown text of ``row`` for ``device`` (for tests and screen readers)."""
        item = self.item(STATUS_ROWS.index(row), self.devices.index(device))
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
        if headers != self._headers:
            self.setHorizontalHeaderLabels(headers)
            self._headers = headers
        self.devices = devices
        for c, d in enumerate(devices):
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
