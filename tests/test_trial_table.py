"""scripts/trial_table.py writes the baseline/adaptive table from run summaries, between markers."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("trial_table", ROOT / "scripts" / "trial_table.py")
assert _spec is not None and _spec.loader is not None
tt = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(tt)


def test_table_is_built_from_the_summaries_and_replaces_only_the_marked_block(tmp_path):
    runs = tmp_path / "runs"
    summ = {
        "seed": 0, "trial_start_s": 16.0, "max_tilt_deg": 49.77, "max_position_error_m": 1.142,
        "settling_s": {"horizontal": None}, "crashed": True, "plant_crashed_at_s": 17.86,
    }  # fmt: skip
    (runs / "fail-prop1").mkdir(parents=True)
    (runs / "fail-prop1" / "summary.json").write_text(json.dumps(summ))
    doc = tmp_path / "control.md"
    doc.write_text(f"# head\n\n{tt.BEGIN}\nOLD-TABLE\n{tt.END}\n\ntail\n")
    args = ["--table-only", "--only", "fail-prop1", "--runs", str(runs), "--doc", str(doc)]
    assert tt.main(args) == 0
    text = doc.read_text()
    assert text.startswith("# head\n") and text.endswith("\ntail\n") and "OLD-TABLE" not in text
    row = next(line for line in text.splitlines() if line.startswith("| `fail-prop1`"))
    assert "49.8 / not flown" in row and "1.14 / not flown" in row
    assert "horizontal not settled / not flown" in row and "yes (t = 1.86 s)" in row
    assert tt.main(args) == 0 and doc.read_text().count(tt.BEGIN) == 1
