"""Inputs whose size or rate would exhaust the machine are refused before anything is
allocated: a one-line error, exit 3 for a file's value, 2 for a command-line value."""

from __future__ import annotations

import time

import pytest

from shimmerlive.cli import main


def _scenario(tmp_path, body):
    path = tmp_path / "s.toml"
    path.write_text("sample_rate_hz = 51.2\n" + body)
    return path


LONG_STANDS = '[[segment]]\nkind = "stand"\nseconds = 86400\n' * 1000  # 1000 days
LONG_LEGS = '[[segment]]\nkind = "walk"\ncadence_ppm = 100\npath = [["straight", 10000]]\n' * 1000


@pytest.mark.parametrize("body", [LONG_STANDS, LONG_LEGS], ids=["1000-days", "1000-legs-of-10km"])
@pytest.mark.parametrize("command", ["simulate", "live"])
def test_a_scenario_too_long_to_simulate_is_refused_at_once(capsys, tmp_path, body, command):
    path = _scenario(tmp_path, body)
    argv = (
        ["simulate", "--scenario", str(path), "-o", str(tmp_path / "x.mcap")]
        if command == "simulate"
        else ["live", "--simulate", str(path), "--headless"]
    )
    t0 = time.monotonic()
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 3 and "more than the simulator holds" in err, err
    assert len(err.strip().splitlines()) == 1
    assert time.monotonic() - t0 < 10  # refused from the file, not after simulating
    assert not list(tmp_path.glob("x.mcap*"))


@pytest.mark.parametrize(
    "argv",
    [
        ["live", "--simulate", "demo", "--headless", "--speed", "inf"],
        ["live", "--simulate", "demo", "--headless", "--speed", "0"],
        ["live", "--simulate", "demo", "--headless", "--duration", "nan"],
        ["demo", "--headless", "--speed", "1e9"],
        ["replay", "x.mcap", "--speed", "inf"],
        ["live", "--simulate", "demo", "--headless", "--placement", "knee"],
    ],
    ids=["live-speed-inf", "live-speed-0", "live-duration-nan", "demo-speed-huge",
         "replay-speed-inf", "live-placement"],
)  # fmt: skip
def test_impossible_command_line_values_are_usage_errors(capsys, tmp_path, monkeypatch, argv):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exc:  # argparse's own check (replay)
        code = main(argv)
        raise SystemExit(code)
    err = capsys.readouterr().err
    assert exc.value.code == 2, err
    assert "Traceback" not in err and "internal error" not in err
