"""Headless `live --protocol`: the seed's protocol walked by the emulated unit, one row per walk
with target, verdict and reasons, the session record in the report and the recording."""

from __future__ import annotations

import csv
import json

from shimmerlive.cli import main
from shimmerlive.sources.recording import read_recording


def test_the_thesis_protocol_headless_gives_nine_walks_with_verdicts(tmp_path, capsys):
    report, walks, rec = tmp_path / "r.json", tmp_path / "w.csv", tmp_path / "s.mcap"
    code = main(
        [
            "live", "--simulate", "thesis", "--protocol", "thesis", "--headless", "--speed", "40",
            "--subject", "S01", "--operator", "op", "--report", str(report),
            "--walks-csv", str(walks), "--record", str(rec),
        ]
    )  # fmt: skip
    out, err = capsys.readouterr()
    assert code == 0, err
    r = json.loads(report.read_text())
    assert r["session"]["subject"] == "S01" and r["session"]["protocol"] == "thesis"
    assert r["session"]["operator"] == "op" and r["session"]["placement"] == {"right": "ankle"}
    # the default name says where the unit is worn (the scenario's ankle; recordings/README.md)
    assert r["session"]["name"].endswith("_thesis-s01-ankle")
    rows = r["devices"][0]["walks"]
    assert [w["target_ppm"] for w in rows] == [70.0] * 3 + [85.0] * 3 + [100.0] * 3
    assert [w["label"] for w in rows][:2] == ["walk 70 ppm #1", "walk 70 ppm #2"]
    for w in rows:
        assert w["verdict"] in ("valid", "attention", "invalid")
        assert isinstance(w["reasons"], list)
        assert abs(w["step_frequency_ppm"] - w["target_ppm"]) < 0.05 * w["target_ppm"]
    assert r["summary"]["verdicts"]["valid"] == 9  # a clean simulated session: nothing to flag
    with walks.open() as f:
        table = list(csv.DictReader(f))
    assert len(table) == 9 and table[0]["verdict"] == "valid" and table[0]["target_ppm"] == "70.0"
    assert "step: walk 70 ppm #1 at 70 steps/min" in err  # the terminal follows the steps
    assert out.count("valid") >= 9  # the per-walk table, with verdicts
    recorded = read_recording(rec)
    texts = [lab.text for lab in recorded.labels]
    assert texts.count("baseline") >= 9 and "walk 100 ppm #3" in texts
    assert all(lab.kind in ("baseline", "walk") for lab in recorded.labels)
    # `process` of the recording reports the session record the live run had
    again = tmp_path / "again.json"
    assert main(["process", str(rec), "--report", str(again)]) == 0
    assert json.loads(again.read_text())["session"] == r["session"]


#: stand 12 s, walk 16 m at 100 steps/min, stand 14 s, walk again, stand 8 s: the scenario and
#: the protocol that follows it
_PLAN = (("stand", 12), ("walk 1", 16), ("stand", 14), ("walk 2", 16), ("stand", 8))


def _scenario_toml() -> str:
    head = 'sample_rate_hz = 51.2\nseed = 3\n[sensor]\nplacement = "ankle"\nside = "right"\n'
    segments = [
        f'[[segment]]\nkind = "stand"\nseconds = {n}\n'
        if what == "stand"
        else f'[[segment]]\nkind = "walk"\nlabel = "{what}"\ncadence_ppm = 100\n'
        f'path = [["straight", {n}]]\n'
        for what, n in _PLAN
    ]
    return head + "".join(segments)


def _protocol_toml() -> str:
    steps = [
        f'[[step]]\nkind = "baseline"\nseconds = {n}\n'
        if what == "stand"
        else f'[[step]]\nkind = "walk"\nlabel = "{what}"\ntarget_ppm = 100\n'
        for what, n in _PLAN
    ]
    return 'name = "two"\n' + "".join(steps)


def _late_or_early(monkeypatch, *, start_late_s: float, end_early_s: float) -> None:
    """The operator's Next as the simulated subject is driven: each walk's step starts
    ``start_late_s`` after the subject set off, and ends ``end_early_s`` before they stop."""
    import shimmerlive.commands._protocol as protocol_module  # `live` imports it when it runs

    exact = protocol_module.scenario_boundaries

    def shifted(truth):
        at = exact(truth)
        return [t + (start_late_s if k % 2 == 0 else -end_early_s) for k, t in enumerate(at)]

    monkeypatch.setattr(protocol_module, "scenario_boundaries", shifted)


def _walk_rows(tmp_path, name):
    scenario, protocol = tmp_path / "two.toml", tmp_path / "two-steps.toml"
    scenario.write_text(_scenario_toml())
    protocol.write_text(_protocol_toml())
    report, rec = tmp_path / f"{name}.json", tmp_path / f"{name}.mcap"
    code = main(
        [
            "live", "--simulate", str(scenario), "--protocol", str(protocol), "--headless",
            "--speed", "40", "--report", str(report), "--record", str(rec),
        ]
    )  # fmt: skip
    assert code == 0
    again = tmp_path / f"{name}-again.json"
    assert main(["process", str(rec), "--report", str(again)]) == 0
    rows = [json.loads(p.read_text())["devices"][0]["walks"] for p in (report, again)]
    return [[(w["label"], w["verdict"], " ".join(w["reasons"])) for w in r] for r in rows]


def test_a_late_next_names_the_walk_and_does_not_count_its_first_steps_as_baseline_unrest(
    tmp_path, monkeypatch
):
    # the walk's step starts 1.5 s after the subject set off: its label was once named after the
    # baseline (whose open version stayed in force for ever) and its first steps were counted as
    # the baseline's unrest
    _late_or_early(monkeypatch, start_late_s=1.5, end_early_s=0.0)
    live, processed = _walk_rows(tmp_path, "late")
    assert live == [("walk 1", "valid", ""), ("walk 2", "valid", "")]
    assert processed == live


def test_a_baseline_that_began_while_the_subject_still_walked_is_flagged_live_and_offline(
    tmp_path, monkeypatch
):
    # Next pressed 4 s before the subject stopped: the baseline before walk 2 holds walking
    _late_or_early(monkeypatch, start_late_s=0.0, end_early_s=4.0)
    live, processed = _walk_rows(tmp_path, "early")
    assert [r[:2] for r in live] == [("walk 1", "valid"), ("walk 2", "attention")]
    assert "the baseline before the walk was not still" in live[1][2]
    assert processed == live  # a recording's baselines are checked as live ones are


def test_a_label_is_typed_without_stopping_the_protocol() -> None:
    """`l` in a headless protocol read the label in one go: the protocol's steps stood still
    until Enter, then fired back to back, and the next walk took the wrong step's name."""
    import io
    import queue

    from shimmerlive.commands._protocol import handle_keys

    class Driver:
        def __init__(self) -> None:
            self.keys: queue.SimpleQueue[str] = queue.SimpleQueue()
            self.labels: list[str] = []
            self.steps = 0
            self.boundaries = None  # real units: the operator's keys lead

        def next_step(self) -> None:
            self.steps += 1

        def free_label(self, text: str) -> None:
            self.labels.append(text)

    d, out = Driver(), io.StringIO()
    for ch in "lx1":
        d.keys.put(ch)
    handle_keys(d, out)  # returns at once, the label half typed
    assert d.labels == [] and out.getvalue().endswith("cancel): x1")
    for ch in "n2\x7f3\r":  # n is a letter of the label while typing
        d.keys.put(ch)
    handle_keys(d, out)
    assert d.labels == ["x1n3"] and d.steps == 0
    for ch in "nlz\x1bn":
        d.keys.put(ch)
    handle_keys(d, out)
    assert d.labels == ["x1n3"] and d.steps == 2 and "(cancelled)" in out.getvalue()
    # with the steps following a simulated subject an n put them a step behind for good
    d.boundaries = [10.0, 40.0]
    d.keys.put("n")
    handle_keys(d, out)
    assert d.steps == 2 and out.getvalue().endswith(
        "n does nothing here: the steps follow the simulated subject's walks\n"
    )


def test_a_protocol_file_is_named_by_its_own_name_as_in_the_panel(tmp_path, capsys):
    import argparse

    from shimmerlive.commands.live import session_record

    f = tmp_path / "p.toml"
    f.write_text('name = "short"\n[[step]]\nkind = "baseline"\nseconds = 8\n')
    args = argparse.Namespace(
        subject="S01", session=None, operator=None, notes=None, protocol=str(f)
    )
    record = session_record(args, {"right": "ankle"})
    assert record.protocol == "short"  # it was the file's stem, "p"; the panel's was "short"
    # a file without a name is named by its stem, a built-in one by its name
    f.write_text('[[step]]\nkind = "baseline"\nseconds = 8\n')
    assert session_record(args, {}).protocol == "p"
    args.protocol = "thesis"
    assert session_record(args, {}).protocol == "thesis"
    # a bad protocol file is its own error (exit 3), not the subject's
    f.write_text("[[step")
    args.protocol = str(f)
    assert main(["live", "--simulate", "demo", "--headless", "--protocol", str(f)]) == 3
    assert "not valid TOML" in capsys.readouterr().err


def test_a_label_with_a_protocol_is_refused(tmp_path, capsys):
    """``--label`` stood over every protocol step: the walks lost their names, targets and
    expected distances without a word. The two together are now refused before anything
    runs."""
    argv = ["live", "--simulate", "--speed", "20", "--headless", "--protocol", "thesis",
            "--label", "my walk", "--report", str(tmp_path / "r.json")]  # fmt: skip
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--label and --protocol both label the session" in err[0]
    assert not list(tmp_path.iterdir())
