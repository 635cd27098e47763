"""The metronome (cockpit/metronome.py): beat grid, click rendering, audio and its absence.

Timing accuracy is measured in tests/benchmarks/metronome.py, not here.
"""

from __future__ import annotations

import sys
import time
import types
from typing import ClassVar

import numpy as np
import pytest

from shimmerlive.cockpit.metronome import (
    IsolatedMetronome,
    Metronome,
    audio_output,
    click_sound,
    period_ns,
    render_clicks,
)


def test_period_and_click():
    assert period_ns(70) == 857_142_857 and period_ns(100) == 600_000_000
    with pytest.raises(ValueError, match="must be positive"):
        period_ns(0)
    c = click_sound(48_000)
    assert c.shape == (1440,) and np.abs(c).max() == pytest.approx(1.0)
    assert np.abs(c[-100:]).max() < 0.01  # it dies away


def test_clicks_land_on_their_frames_across_buffers_without_drift():
    click = np.ones(10)
    period = 48_000 * 60 / 85  # 33882.35… frames: the fraction must not accumulate
    frames = 4096
    beats = []
    whole = []
    for i in range(200):
        buf = np.zeros(frames)
        beats += render_clicks(buf, i * frames, period_frames=period, click=click, volume=0.5)
        whole.append(buf)
    signal = np.concatenate(whole)
    ks = [k for k, _ in beats]
    assert ks == list(range(len(ks))) and len(ks) == int(200 * frames / period) + 1
    for k, frame in beats:
        assert frame == round(k * period)
        assert np.all(signal[frame : frame + 10] == 0.5)
    assert signal.sum() == pytest.approx(0.5 * 10 * len(ks), abs=5)  # last click may be cut
    # a click that straddles two buffers is continued in the second
    a, b = np.zeros(5), np.zeros(5)
    render_clicks(a, 0, period_frames=100.0, click=np.arange(1.0, 8.0), volume=1.0)
    render_clicks(b, 5, period_frames=100.0, click=np.arange(1.0, 8.0), volume=1.0)
    assert list(a) + list(b[:2]) == [1, 2, 3, 4, 5, 6, 7] and b[2:].sum() == 0


def test_without_audio_the_beat_is_visible_and_says_so():
    audio, line = audio_output()
    if audio is not None:
        pytest.skip("this machine has an audio output")
    assert "shown, not heard" in line
    seen = []
    m = Metronome(on_beat=seen.append)
    assert not m.audible and m.status == line
    m.start(600)  # 10 beats per second, to keep the test short
    time.sleep(0.35)
    assert m.running
    m.stop()
    assert not m.running
    beats = m.beats
    assert 3 <= len(beats) <= 5 and seen == beats
    assert [b.index for b in beats] == list(range(len(beats)))
    assert all(b.due_ns == m.start_ns + b.index * period_ns(600) for b in beats)
    assert all(b.given_ns >= b.due_ns and not b.audible for b in beats)
    n = len(beats)
    time.sleep(0.15)
    assert len(m.beats) == n  # stopped means stopped
    m.start(600)
    time.sleep(0.05)
    m.close()
    assert len(m.beats) > n and m.beats[n].index == 0  # a new walk starts a new grid


def test_volume_is_kept_within_0_and_1():
    m = Metronome(audio=False, volume=3.0)
    assert m.volume == 1.0 and m.status == "visible beat only (audio off)"
    m.volume = -1
    assert m.volume == 0.0


class _FakeStream:
    """Stands in for sounddevice.OutputStream: runs the callback for 2 s of frames at start."""

    instances: ClassVar[list[_FakeStream]] = []

    def __init__(self, *, samplerate, channels, dtype, latency, callback):
        self.rate, self.callback = samplerate, callback
        self.latency = 0.012
        self.out = []
        self.stopped = False
        _FakeStream.instances.append(self)

    def start(self):
        for _ in range(2 * self.rate // 512):
            buf = np.zeros((512, 1), dtype=np.float32)
            self.callback(buf, 512, None, None)
            self.out.append(buf[:, 0].copy())

    def stop(self):
        self.stopped = True

    def close(self):
        pass


def test_with_audio_the_clicks_are_written_at_their_frames(monkeypatch):
    fake = types.ModuleType("sounddevice")
    fake.OutputStream = _FakeStream
    fake.query_devices = lambda kind: {"name": "Fake speakers"}
    monkeypatch.setitem(sys.modules, "sounddevice", fake)
    _FakeStream.instances.clear()
    audio, line = audio_output()
    assert audio is not None and line == "metronome click on Fake speakers"
    m = Metronome(audio=audio, volume=0.25)
    m.start(120)  # 0.5 s period: beats at 0, 0.5, 1.0, 1.5 s of the 2 s rendered
    m.stop()
    stream = _FakeStream.instances[-1]
    assert stream.stopped
    signal = np.concatenate(stream.out)
    beats = m.beats
    assert [b.index for b in beats] == [0, 1, 2, 3] and all(b.audible for b in beats)
    for b in beats:
        frame = b.index * 24_000
        assert np.abs(signal[frame : frame + 200]).max() == pytest.approx(0.25, rel=0.01)
        assert b.given_ns - b.due_ns == 0  # on the card's frame grid
        assert b.due_ns == m.start_ns + 12_000_000 + b.index * 500_000_000  # + output latency
    assert np.abs(signal[12_000:13_000]).max() == 0.0  # silence between clicks


def test_an_audio_failure_falls_back_to_the_visible_beat(monkeypatch):
    class Broken:
        def open(self, *a):
            raise RuntimeError("device unplugged")

        def close(self):
            pass

    m = Metronome(audio=Broken())
    m.start(600)
    time.sleep(0.05)
    m.stop()
    assert not m.audible and "device unplugged" in m.status and m.beats


def test_the_isolated_metronome_beats_in_its_own_process():
    seen = []
    m = IsolatedMetronome(audio=False, on_beat=seen.append)
    assert m._proc is None  # nothing spawned until asked
    m.start(600)
    pid = m._proc.pid
    time.sleep(0.35)
    m.volume = 0.3
    m.stop()
    beats = m.beats
    assert 3 <= len(beats) <= 5 and [b.index for b in beats] == list(range(len(beats)))
    assert all(b.due_ns == m.start_ns + b.index * period_ns(600) for b in beats)
    assert seen == beats and m.status == "visible beat only (audio off)"
    with pytest.raises(ValueError, match="must be positive"):
        m.start(-1)
    m.close()
    assert m._proc is None
    import os

    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)  # the beat process is gone
