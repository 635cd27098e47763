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
