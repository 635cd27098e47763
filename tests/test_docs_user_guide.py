"""docs/user-guide.md cannot rot: its shimmerlive commands are run (or parsed), its quoted
messages compared with what the tool prints.

- a ```sh block: each line is a shimmerlive command, run in order in one empty folder (with
  ``tests/data`` beside it), exit 0; a block followed by ``<!-- checked, not run: … -->`` is
  parsed by the real command line instead (it needs a unit, a display or minutes);
- a ```console block: ``$ command`` then the lines it must print, exactly;
- a ```text block: a message that cannot be produced here, compared with the code's own text;
- a plain ``` block: operating-system commands (install, pairing), not run.
"""

from __future__ import annotations

import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from shimmerlive.cli import build_parser
from shimmerlive.errors import UsageError
from shimmerlive.ui.qt import check_platform

ROOT = Path(__file__).resolve().parents[1]
GUIDE = ROOT / "docs" / "user-guide.md"
FENCE = re.compile(r"^```(\w*)\n(.*?)^```\n(\s*<!-- checked, not run[^>]*-->)?", re.M | re.S)


def _blocks() -> list[tuple[str, str, bool]]:
    text = GUIDE.read_text(encoding="utf-8")
    return [(m.group(1), m.group(2), bool(m.group(3))) for m in FENCE.finditer(text)]


def _command(line: str) -> tuple[dict[str, str | None], list[str]]:
    """Environment changes (None: unset) and the shimmerlive arguments of one line."""
    words = shlex.split(line)
    env: dict[str, str | None] = {}
    if words and words[0] == "env":
        words = words[1:]
        while words and words[0] == "-u":
            env[words[1]] = None
            words = words[2:]
    while words and re.match(r"^[A-Z_]+=", words[0]):
        name, _, value = words.pop(0).partition("=")
        env[name] = value
    assert words and words[0] == "shimmerlive", f"not a shimmerlive command: {line!r}"
    return env, words[1:]


def _run(cwd: Path, line: str) -> subprocess.CompletedProcess[str]:
    changes, args = _command(line)
    env = dict(os.environ)
    env.pop("QT_QPA_PLATFORM", None)  # as a user's terminal has it
    for name, value in changes.items():
        if value is None:
            env.pop(name, None)
        else:
            env[name] = value
    return subprocess.run(
        [sys.executable, "-m", "shimmerlive", *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=180,
    )


def test_every_command_of_the_user_guide_runs_or_parses(tmp_path):
    shutil.copytree(ROOT / "tests" / "data", tmp_path / "tests" / "data")
    kinds = {"sh": 0, "parsed": 0, "console": 0}
    for lang, body, parse_only in _blocks():
        lines = [ln for ln in body.splitlines() if ln.strip()]
        if lang == "sh" and parse_only:
            for line in lines:
                _, args = _command(line)
                build_parser().parse_args(args)  # exits (fails the test) on a wrong flag
                kinds["parsed"] += 1
        elif lang == "sh":
            for line in lines:
                proc = _run(tmp_path, line)
                assert proc.returncode == 0, f"{line}\n{proc.stderr}"
                kinds["sh"] += 1
        elif lang == "console":
            assert lines[0].startswith("$ "), body
            proc = _run(tmp_path, lines[0][2:])
            said = (proc.stdout + proc.stderr).splitlines()
            for expected in lines[1:]:
                assert expected in said, f"{lines[0]} printed:\n{proc.stdout}{proc.stderr}"
            kinds["console"] += 1
        else:
            assert lang in ("", "text"), f"a ```{lang} block is neither run nor checked"
    assert kinds["sh"] >= 8 and kinds["parsed"] >= 3 and kinds["console"] >= 6, kinds
    assert (tmp_path / "panel.png").stat().st_size > 10_000  # the panel ran, offscreen


def test_the_quoted_missing_library_message_is_the_panels():
    quoted = [body.strip() for lang, body, _ in _blocks() if lang == "text"]
    missing = ("libxcb-icccm.so.4", "libxcb-keysyms.so.1")
    with pytest.raises(UsageError) as err:
        check_platform({"DISPLAY": ":0"}, platform="linux", loads=lambda lib: lib not in missing)
    assert f"shimmerlive: error: {err.value}" in quoted


def test_the_guide_shows_the_panel_picture():
    assert "](img/panel-protocol.png)" in GUIDE.read_text(encoding="utf-8")
    assert (ROOT / "docs" / "img" / "panel-protocol.png").stat().st_size > 50_000
