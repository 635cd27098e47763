"""Running a protocol from the terminal (headless ``live --protocol``): the steps' labels go to the
run, baselines end by their countdown, a walk ends when the analysis sees the subject stand
again (or on ``n``), and the metronome beats each walk's target cadence.

With a simulated unit the scenario is the protocol being walked: each step starts where the
scenario's segment starts, so the labels fit the walks exactly.

Keys on a terminal: ``n`` ends the step in force and starts the next; ``l`` reads a label typed
on the next line (a free label, in force until the next step).
"""

from __future__ import annotations

import contextlib
import logging
import os
import queue
import sys
import threading
import time
from collections.abc import Iterator, Sequence
from typing import Any, TextIO

from shimmerlive.cockpit.protocol import LabelUpdate, Protocol, ProtocolRunner

# `live` takes it from here (its tests shift the boundaries here)
from shimmerlive.cockpit.protocol import scenario_boundaries as scenario_boundaries
from shimmerlive.pipeline.run import Run, Status
from shimmerlive.records import MetronomeBeat

logger = logging.getLogger(__name__)


class ProtocolDriver:
    """Drives ``protocol`` on ``run`` from its status (call :meth:`tick` often, on the
    controlling thread).

    ``boundaries_s``: the sensor times at which each step after the first starts (a simulated
    scenario's segment boundaries); ``None`` for real units (countdowns, the end of each walk,
    keys). ``metronome`` is given each walk's target cadence (``None``: no metronome).
    """

    def __init__(
        self,
        protocol: Protocol,
        run: Run,
        stream: TextIO,
        *,
        boundaries_s: Sequence[float] | None = None,
        metronome: Any = None,
    ) -> None:
        self.runner = ProtocolRunner(protocol)
        self.run = run
        self.stream = stream
        self.boundaries = list(boundaries_s) if boundaries_s is not None else None
        self.metronome = metronome
        self._walks_seen = 0
        self._beats_sent = 0
        self._started = False

    # -- the steps ---------------------------------------------------------------------------

    def start(self) -> None:
        """The first step starts with the run."""
        if self.runner.steps:
            self._apply(self.runner.next(self.run.now_s(), time.time_ns()))
        self._started = True

    def next_step(self) -> None:
        """The operator's ``n``: the step in force ends, the next starts."""
        self._apply(self.runner.next(self.run.now_s(), time.time_ns()))

    def free_label(self, text: str) -> None:
        """The operator's ``l``: a typed label, in force until the next step."""
        self._apply(self.runner.set_free_label(text, self.run.now_s(), time.time_ns()))

    def tick(self, status: Status) -> None:
        if not self._started or self.runner.finished:
            self._send_beats()
            return
        now = max(status.last_t_s.values(), default=0.0)
        current = self.runner.current
        if self.boundaries is not None:
            while self.boundaries and now >= self.boundaries[0]:
                at = self.boundaries.pop(0)
                self._apply(self.runner.next(at, time.time_ns()))
        elif current is not None and current.step.kind == "baseline":
            remaining = self.runner.remaining_s(now)
            if remaining is not None and remaining <= 0:
                self.next_step()
        elif current is not None and len(status.walks) > self._walks_seen:
            self.next_step()  # the analysis saw the walk end: the subject stands again
        self._walks_seen = len(status.walks)
        self._send_beats()

    def finish(self) -> None:
        """The run is ending: the step in force ends now, the metronome stops."""
        if self.runner.steps and not self.runner.finished:
            self._apply(self.runner.end(self.run.now_s()))
        if self.metronome is not None:
            self.metronome.stop()
        self._send_beats()

    def _apply(self, update: LabelUpdate) -> None:
        for ended in (*update.ended, *update.withdrawn_records()):
            self.run.inject(ended)
        label = update.in_force
        if label is not None and label not in update.ended:
            self.run.inject(label)
            target = f" at {label.target_ppm:g} steps/min" if label.target_ppm else ""
            self._line(f"step: {label.text}{target}")
        self._follow(label)

    def _follow(self, label: Any) -> None:
        if self.metronome is None:
            return
        if label is not None and label.kind == "walk" and label.target_ppm:
            self.metronome.start(float(label.target_ppm))
        else:
            self.metronome.stop()

    def _send_beats(self) -> None:
        if self.metronome is None:
            return
        beats = self.metronome.beats
        for beat in beats[self._beats_sent :]:
            self.run.inject(
                MetronomeBeat(
                    host_time_ns=int(beat.wall_ns),
                    ppm=float(self.metronome.ppm or 0.0),
                    index=int(beat.index),
                    audible=bool(beat.audible),
                )
            )
        self._beats_sent = len(beats)

    def _line(self, text: str) -> None:
        self.stream.write(f"shimmerlive: {text}\n")
        self.stream.flush()


@contextlib.contextmanager
def terminal_keys(driver: ProtocolDriver, stream: TextIO) -> Iterator[None]:
    """While the block runs, keys on a terminal drive the protocol (``n`` next step, ``l`` a
    typed label); nothing happens when stdin is not a terminal."""
    if not sys.stdin.isatty() or os.name != "posix":
        yield
        return
    import termios
    import tty

    fd = sys.stdin.fileno()
    old = termios.tcgetattr(fd)
    keys: queue.SimpleQueue[str] = queue.SimpleQueue()
    stop = threading.Event()

    def read() -> None:
        import codecs
        import select

        # one byte at a time, decoded as a stream: "Rücken" read "R\ufffd\ufffdcken"
        decoder = codecs.getincrementaldecoder("utf-8")(errors="replace")
        while not stop.is_set():
            ready, _, _ = select.select([fd], [], [], 0.2)
            if ready:
                for ch in decoder.decode(os.read(fd, 1)):
                    keys.put(ch)

    if driver.boundaries is not None:  # the steps follow the simulated subject's
        stream.write("shimmerlive: keys: l = type a label, Ctrl-C = stop\n")
    else:
        stream.write("shimmerlive: keys: n = next step, l = type a label, Ctrl-C = stop\n")
    tty.setcbreak(fd)
    reader = threading.Thread(target=read, name="shimmerlive-keys", daemon=True)
    reader.start()
    driver.keys = keys  # type: ignore[attr-defined]
    try:
        yield
    finally:
        stop.set()
        reader.join(1.0)
        termios.tcsetattr(fd, termios.TCSADRAIN, old)


def handle_keys(driver: ProtocolDriver, stream: TextIO) -> None:
    """Act on the keys typed since the last call (the controlling thread), without waiting:
    a label is typed over several calls (echoed; Backspace deletes, Esc cancels, Enter sets
    it), so the protocol's steps, the status lines and the walk rows go on meanwhile. (Read
    in one go, the protocol stood still while the label was typed, its missed steps then fired
    back to back and the next walk was named after the wrong step.)"""
    keys: queue.SimpleQueue[str] | None = getattr(driver, "keys", None)
    if keys is None:
        return
    typing: list[str] | None = getattr(driver, "typing", None)
    while True:
        try:
            key = keys.get_nowait()
        except queue.Empty:
            break
        if typing is None:
            if key == "n" and driver.boundaries is not None:
                # one n put the steps a step behind the simulated subject for good: every
                # later walk was named "baseline"
                stream.write(
                    "shimmerlive: n does nothing here: the steps follow the simulated "
                    "subject's walks\n"
                )
            elif key == "n":
                driver.next_step()
            elif key == "l":
                typing = []
                stream.write("shimmerlive: label (Enter to set, Esc to cancel): ")
        elif key in ("\n", "\r"):
            stream.write("\n")
            text = "".join(typing).strip()
            typing = None
            if text:
                driver.free_label(text)
        elif key == "\x1b":
            stream.write(" (cancelled)\n")
            typing = None
        elif key in ("\x7f", "\b"):
            if typing:
                typing.pop()
                stream.write("\b \b")
        elif key.isprintable():
            typing.append(key)
            stream.write(key)
        stream.flush()
    driver.typing = typing  # type: ignore[attr-defined]
