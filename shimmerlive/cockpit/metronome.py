"""The metronome: a click at the walk's target cadence, drift-free, with a volume control; a
visible beat (and one line saying so) where there is no audio output; every beat recorded.

The panel runs it in a process of its own (:class:`IsolatedMetronome`), so that the analysis
threads, which hold Python's GIL for milliseconds at a time, never delay a beat; on Linux its
beat thread also asks for soft real-time scheduling where the system allows it.

Beat k is due at ``start + k·period`` (period = 60 s / cadence, one click per step), computed
from k each time, so timing errors never add up. Two ways to give the beats:

- **audio** (``sounddevice``, PortAudio: Linux, Windows, macOS): an output stream runs while the
  metronome does and its callback writes each click into the buffer at the exact frame it is due
  (:func:`render_clicks`), so the sound card's clock is the metronome's clock and the click is
  sample-accurate. The visible beat follows the same beats.
- **visible only** (no PortAudio, or no output device, as on a headless machine): a thread
  sleeps until each beat is due.

:attr:`Metronome.beats` lists every :class:`Beat` given, with the time it was due and the time
it was given (host monotonic and wall clock, nanoseconds), so the cadence achieved can be
compared with the beat actually given. With audio, "given" is the frame the click was written
to, on the sound card's clock, placed on the host clock at the stream's start plus its output
latency (a sound card's clock may run up to about 0.01 % off the host's).
``tests/benchmarks/metronome.py`` measures the timing.
"""

from __future__ import annotations

import contextlib
import logging
import math
import multiprocessing
import os
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from shimmerlive.records import FloatArray

logger = logging.getLogger(__name__)

__all__ = [
    "AnyMetronome",
    "AudioClick",
    "Beat",
    "IsolatedMetronome",
    "Metronome",
    "audio_output",
    "click_sound",
    "open_metronome",
    "period_ns",
    "render_clicks",
]

SAMPLE_RATE_HZ = 48_000


def period_ns(ppm: float) -> int:
    """The beat period of a cadence in steps per minute (one click per step)."""
    if not (math.isfinite(ppm) and ppm > 0):
        raise ValueError(f"metronome cadence must be positive (got {ppm})")
    return round(60e9 / ppm)


@dataclass(frozen=True, slots=True)
class Beat:
    """One beat: its index from the start, when it was due and when it was given (host
    monotonic ns, and the wall clock ``time.time_ns`` at that moment), and whether it was
    heard (``audible``) or only shown."""

    index: int
    due_ns: int
    given_ns: int
    wall_ns: int
    audible: bool


def click_sound(sample_rate_hz: int = SAMPLE_RATE_HZ, *, seconds: float = 0.03) -> FloatArray:
    """A short woodblock-like click: a 1.6 kHz tone with a fast decay, peak 1."""
    n = max(1, round(seconds * sample_rate_hz))
    t = np.arange(n) / sample_rate_hz
    wave = np.sin(2 * np.pi * 1600.0 * t) * np.exp(-t / (seconds / 5.0))
    return np.asarray(wave / np.abs(wave).max(), dtype=np.float64)


def render_clicks(
    out: FloatArray,
    first_frame: int,
    *,
    period_frames: float,
    click: FloatArray,
    volume: float,
) -> list[tuple[int, int]]:
    """Write the clicks that sound in frames ``first_frame … first_frame + len(out) − 1`` into
    ``out`` (zeroed first). Beat k starts at frame ``round(k · period_frames)``; a click that
    began in an earlier buffer is continued. Returns the ``(k, frame)`` of beats starting here.
    """
    out[:] = 0.0
    n = out.shape[0]
    end = first_frame + n
    started = []
    k = max(0, math.floor((first_frame - click.shape[0]) / period_frames))
    while True:
        start = round(k * period_frames)
        if start >= end:
            break
        lo, hi = max(start, first_frame), min(start + click.shape[0], end)
        if hi > lo:
            out[lo - first_frame : hi - first_frame] += volume * click[lo - start : hi - start]
        if start >= first_frame:
            started.append((k, start))
        k += 1
    return started


class AudioClick:
    """The audio side: a PortAudio output stream (opened per walk) rendering the clicks."""

    def __init__(self, sd: Any) -> None:
        self.sd = sd
        self.stream: Any = None

    def open(
        self,
        period_ns_: int,
        volume: Callable[[], float],
        on_beat: Callable[[int, int, float], None],
    ) -> None:
        """Start the stream. ``on_beat(k, frame, latency_s)`` is called from the audio thread
        for each beat written (``latency_s``: the stream's output latency)."""
        rate = SAMPLE_RATE_HZ
        click = click_sound(rate)
        period_frames = period_ns_ * rate / 1e9
        frame = [0]
        latency = [0.0]

        def callback(outdata: Any, frames: int, _time: Any, _status: Any) -> None:
            buf = np.zeros(frames)
            for k, f in render_clicks(
                buf, frame[0], period_frames=period_frames, click=click, volume=volume()
            ):
                on_beat(k, f, latency[0])
            outdata[:, 0] = buf
            frame[0] += frames

        self.stream = self.sd.OutputStream(
            samplerate=rate, channels=1, dtype="float32", latency="high", callback=callback
        )
        latency[0] = float(self.stream.latency)
        self.stream.start()

    def close(self) -> None:
        if self.stream is not None:
            try:
                self.stream.stop()
                self.stream.close()
            finally:
                self.stream = None


#: the end of :func:`audio_output`'s line without audio, as the panel shows it (its beat)
_SHOWN_NOT_HEARD = ("the metronome beat is shown, not heard", "the beat is shown, not heard")


def without_display(status: str) -> str:
    """:func:`audio_output`'s line for a terminal, where no beat is shown: "no click"."""
    for words in _SHOWN_NOT_HEARD:
        status = status.replace(words, "no click")
    return status


def audio_output() -> tuple[AudioClick | None, str]:
    """The audio output if there is one, else ``None``; and one line saying which."""
    try:
        import sounddevice as sd
    except OSError as exc:  # the PortAudio library is missing
        return None, (
            f"no audio output ({exc}; on Debian/Ubuntu: sudo apt-get install libportaudio2): "
            "the metronome beat is shown, not heard"
        )
    except ImportError:
        return None, "no audio output (sounddevice not installed): the beat is shown, not heard"
    try:
        device = sd.query_devices(kind="output")
    except Exception as exc:  # PortAudioError: no default output device
        return None, f"no audio output device ({exc}): the metronome beat is shown, not heard"
    return AudioClick(sd), f"metronome click on {device.get('name', 'the default output')}"


def _raise_priority() -> bool:
    """Ask for soft real-time scheduling for the calling (beat) thread, as audio programs do;
    where the system does not allow it (most user accounts), the beat runs as it is."""
    try:
        policy = os.SCHED_FIFO  # type: ignore[attr-defined,unused-ignore]
        os.sched_setscheduler(0, policy, os.sched_param(10))  # type: ignore[attr-defined,unused-ignore]
    except (AttributeError, OSError):
        return False
    return True


class _BeatLog:
    """What both metronomes share: the cadence in force, the volume and the beats given."""

    def __init__(self, volume: float, on_beat: Callable[[Beat], None] | None) -> None:
        self._volume = min(1.0, max(0.0, float(volume)))
        self.on_beat = on_beat
        self.ppm: float | None = None
        self.start_ns = 0
        self.realtime = False  # the beat thread got soft real-time scheduling
        self._lock = threading.Lock()
        self._beats: list[Beat] = []

    @property
    def running(self) -> bool:
        return self.ppm is not None

    @property
    def volume(self) -> float:
        return self._volume

    @volume.setter
    def volume(self, value: float) -> None:
        self._volume = min(1.0, max(0.0, float(value)))
        self._volume_changed()

    def _volume_changed(self) -> None:
        """The volume changed (the isolated metronome tells its process)."""

    @property
    def beats(self) -> list[Beat]:
        """Every beat given since the metronome was made (a copy)."""
        with self._lock:
            return list(self._beats)

    def _record(self, beat: Beat) -> None:
        with self._lock:
            self._beats.append(beat)
        if self.on_beat is not None:
            try:
                self.on_beat(beat)
            except Exception:  # a display problem must never stop the beat
                logger.exception("metronome beat callback failed")


class Metronome(_BeatLog):
    """Clicks at a cadence while a walk lasts; :meth:`start` and :meth:`stop` with the walk.

    ``audio``: ``True`` (default) uses :func:`audio_output` when there is one, ``False`` gives
    a visible beat only, or pass an :class:`AudioClick`. ``on_beat`` is called for each beat, from
    the metronome's own thread (or the audio thread): keep it short, e.g. hand the beat to the
    GUI thread. :attr:`status` is the one line saying whether the beat is heard.
    """

    def __init__(
        self,
        *,
        audio: AudioClick | bool | None = True,
        volume: float = 0.7,
        on_beat: Callable[[Beat], None] | None = None,
        clock_ns: Callable[[], int] = time.monotonic_ns,
        wall_ns: Callable[[], int] = time.time_ns,
    ) -> None:
        super().__init__(volume, on_beat)
        if audio is True:
            self._audio, self.status = audio_output()
        elif audio is False or audio is None:
            self._audio, self.status = None, "visible beat only (audio off)"
        else:
            self._audio, self.status = audio, "metronome click on the audio output"
        self._clock = clock_ns
        self._wall = wall_ns
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        if self._audio is None:
            logger.info("%s", self.status)

    @property
    def audible(self) -> bool:
        return self._audio is not None

    def prepare(self) -> None:
        """Nothing to prepare in this process (see :meth:`IsolatedMetronome.prepare`)."""

    def start(self, ppm: float) -> None:
        """Start clicking at ``ppm`` now (the first beat at once); restarts if running."""
        period = period_ns(ppm)
        self.stop()
        self._stop.clear()
        self.ppm = ppm
        self.start_ns = self._clock()
        if self._audio is not None:
            try:
                self._start_audio(period)
                return
            except Exception as exc:  # the device went away: fall back to the visible beat
                self._audio.close()
                self._audio = None
                self.status = f"audio output failed ({exc}): the metronome beat is shown"
                logger.warning("%s", self.status)
        self._thread = threading.Thread(
            target=self._run, args=(period,), name="shimmerlive-metronome", daemon=True
        )
        self._thread.start()

    def stop(self) -> None:
        """Stop clicking (the beats given stay in :attr:`beats`)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
            self._thread = None
        if self._audio is not None:
            self._audio.close()
        self.ppm = None

    def close(self) -> None:
        self.stop()

    def _start_audio(self, period: int) -> None:
        assert self._audio is not None
        start = self.start_ns

        def on_beat(k: int, frame: int, latency_s: float) -> None:
            at = start + round(latency_s * 1e9)
            given = at + round(frame * 1e9 / SAMPLE_RATE_HZ)
            self._record(Beat(k, at + k * period, given, self._wall(), True))

        self._audio.open(period, lambda: self._volume, on_beat)

    def _run(self, period: int) -> None:
        self.realtime = _raise_priority()
        start = self.start_ns
        k = 0
        clock = self._clock
        while not self._stop.is_set():
            due = start + k * period
            # sleep until the beat: a woken thread is scheduled at once, where spinning or
            # yielding on a busy machine hands the processor to others for milliseconds
            while (wait_ns := due - clock()) > 0:
                if self._stop.wait(wait_ns / 1e9):
                    return
            given = clock()
            self._record(Beat(k, due, given, self._wall(), False))
            k += 1
            behind = (clock() - start) // period + 1
            if behind > k + 1:  # suspended for more than a beat: skip the beats missed
                k = int(behind)


# --- the metronome in a process of its own --------------------------------------------------


def _beat_process(conn: Any, audio: bool, volume: float) -> None:
    """The child's main loop: an in-process :class:`Metronome` driven over ``conn``."""
    lock = threading.Lock()

    def send(msg: tuple[Any, ...]) -> None:
        with lock:
            conn.send(msg)

    realtime = _raise_priority()  # the beat thread inherits it
    m = Metronome(audio=audio, volume=volume, on_beat=lambda beat: send(("beat", beat)))
    m.realtime = realtime
    send(("ready", m.status, m.audible, realtime))
    try:
        while True:
            try:
                msg = conn.recv()
            except (EOFError, OSError):  # the parent is gone
                break
            if msg[0] == "start":
                m.start(msg[1])
                send(("started", m.start_ns, m.status, m.audible))
            elif msg[0] == "stop":
                m.stop()
                send(("stopped",))
            elif msg[0] == "volume":
                m.volume = msg[1]
            else:
                break
    finally:
        m.close()


class IsolatedMetronome(_BeatLog):
    """A :class:`Metronome` in a process of its own, so that no thread of this process (the
    analysis, holding Python's GIL) can delay a beat; the same interface. The process is
    started by :meth:`prepare` (the panel calls it when a run starts) or the first
    :meth:`start`, and ends with :meth:`close` (or with this process)."""

    def __init__(
        self,
        *,
        audio: bool = True,
        volume: float = 0.7,
        on_beat: Callable[[Beat], None] | None = None,
    ) -> None:
        super().__init__(volume, on_beat)
        self._audio = audio
        self.status = "metronome: ready with the first walk"
        self.audible = False
        self._replies: queue.SimpleQueue[tuple[Any, ...]] = queue.SimpleQueue()
        self._starting = threading.Lock()
        self._conn: Any = None
        self._proc: Any = None
        self._reader: threading.Thread | None = None
        if audio:  # say at once whether the click will be heard
            self.status = audio_output()[1]

    def _volume_changed(self) -> None:
        if self._conn is not None:
            self._conn.send(("volume", self._volume))

    def prepare(self, timeout_s: float = 20.0) -> None:
        """Start the beat process (if not yet) and wait until it is ready (any thread)."""
        with self._starting:
            if self._proc is None:
                self._spawn(timeout_s)

    def _spawn(self, timeout_s: float) -> None:
        ctx = multiprocessing.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(
            target=_beat_process,
            args=(child, self._audio, self._volume),
            name="shimmerlive-metronome",
            daemon=True,
        )
        self._proc.start()
        child.close()
        self._reader = threading.Thread(
            target=self._read, name="shimmerlive-metronome-reader", daemon=True
        )
        self._reader.start()
        _, self.status, self.audible, self.realtime = self._reply("ready", timeout_s)

    def start(self, ppm: float) -> None:
        period_ns(ppm)  # a bad cadence is refused here, not in the child
        self.prepare()
        self._conn.send(("start", ppm))
        _, self.start_ns, self.status, self.audible = self._reply("started")
        self.ppm = ppm

    def stop(self) -> None:
        if self._conn is None or self.ppm is None:
            self.ppm = None
            return
        self._conn.send(("stop",))
        self._reply("stopped")
        self.ppm = None

    def close(self) -> None:
        if self._proc is None:
            return
        with contextlib.suppress(OSError, ValueError):
            self._conn.send(("close",))
        self._proc.join(2.0)
        if self._proc.is_alive():
            self._proc.terminate()
            self._proc.join(2.0)
        self._conn.close()
        self._proc = self._conn = None
        self.ppm = None

    def _reply(self, kind: str, timeout_s: float = 5.0) -> tuple[Any, ...]:
        try:
            msg = self._replies.get(timeout=timeout_s)
        except queue.Empty:
            raise RuntimeError(f"the metronome process did not answer ({kind})") from None
        if msg[0] != kind:
            raise RuntimeError(f"the metronome process answered {msg[0]!r}, not {kind!r}")
        return msg

    def _read(self) -> None:
        conn = self._conn
        while True:
            try:
                msg = conn.recv()
            except (EOFError, OSError):
                return
            if msg[0] != "beat":
                self._replies.put(msg)
                continue
            self._record(msg[1])


AnyMetronome = Metronome | IsolatedMetronome


def open_metronome(
    *, audio: bool = True, volume: float = 0.7, isolated: bool = True
) -> AnyMetronome:
    """The metronome for the panel: in a process of its own unless ``isolated`` is False."""
    return (
        IsolatedMetronome(audio=audio, volume=volume)
        if isolated
        else Metronome(audio=audio, volume=volume)
    )
