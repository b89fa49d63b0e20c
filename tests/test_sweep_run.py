"""Sweeps flown for real: LocalCluster, resume, error and timeout rows, the report, --only.

Tiny runs (1 emulated second each) keep this quick; the separately started cluster,
the killed worker and the Ctrl-C are in tests/test_sweep_cluster.py (slow).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from emulator.testbed.cli import main as fcemu
from emulator.testbed.sweep import spec as sp
from emulator.testbed.sweep.driver import run_sweep
from emulator.testbed.sweep.execute import run_task
from emulator.testbed.sweep.store import read_pandas

TINY = """
[sweep]
name = "tiny"
scenarios = ["hover", "dist-x"]
seed = 11
seconds = 1.0
samples = 2
timeout_s = 300
"""

WALL = {"wall_seconds", "rtf", "task_wall_s", "summary_json", "worker_host"}
"""Columns that hold wall-clock measurements (everything else must repeat exactly)."""


def comparable(df):
    """Rows without the wall-clock columns, by run index (for same-rows comparisons)."""
    keep = [c for c in df.columns if c not in WALL]
    out = df[keep].sort_values("run_index").reset_index(drop=True)
    return out[sorted(out.columns)]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> tuple[Path, Path]:
    d = tmp_path_factory.mktemp("sweep")
    spec_file = d / "tiny.toml"
    spec_file.write_text(TINY)
    out = d / "out"
    outcome = run_sweep(sp.load(spec_file), out, workers=2, progress=False)
    assert (outcome.flown, outcome.failed, outcome.total) == (4, 0, 4)
    return spec_file, out


def test_local_cluster_sweep_writes_one_row_per_run(tiny):
    _, out = tiny
    df = read_pandas(out)
    assert list(df["run_index"]) == [0, 1, 2, 3]
    assert set(df["status"]) == {"ok"}
    assert list(df["scenario"]) == ["hover", "hover", "dist-x", "dist-x"]
    assert (df["sim_seconds"] == 1.0).all()
    assert df["plant_mass_kg"].nunique() == 4  # model mismatch on by default
    assert df["plant_variation_seed"].notna().all()
    assert df["survived"].all()
    assert not df["took_off"].any() and (df["trial_height_m"].abs() < 0.05).all()
    assert df["rerun_command"][2].endswith("--only 2 --out runs/sweep-run-2")
    assert json.loads(df["summary_json"][0])["scenario"] == "hover"


def test_running_the_same_sweep_again_flies_nothing(tiny, capsys):
    spec_file, out = tiny
    assert fcemu(["sweep", str(spec_file), "--out", str(out), "--quiet", "--workers", "1"]) == 0
    text = capsys.readouterr().out
    assert "4 of 4 runs done (4 before, 0 now, 0 failed)" in text


def test_a_row_reflown_alone_gives_the_same_figures(tiny, tmp_path, capsys):
    spec_file, out = tiny
    row = read_pandas(out).iloc[3]
    assert fcemu(["sweep", str(spec_file), "--only", "3", "--out", str(tmp_path)]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert (tmp_path / "law_trace.npz").exists() and (tmp_path / "serial_tx.hxraw").exists()
    for k in ("max_altitude_error_m", "law_steps", "serial_tx_bytes", "main_loop_max_cycles"):
        assert summary[k] == row[k] or (summary[k] is None and row[k] != row[k]), k


def test_report_writes_the_survival_table(tiny, capsys):
    _, out = tiny
    assert fcemu(["sweep-report", str(out)]) == 0
    text = capsys.readouterr().out
    assert "| dist-x | baseline | hexamac | 2 | 0 | 2 | 1 | 2 |" in text  # 1 s: still on the ground
    assert (out / "report" / "survival.csv").exists()
    assert "No gamma axis" in text


def test_a_run_that_raises_or_hangs_becomes_a_row_with_its_error():
    bad = sp.Run(7, "hover", 1, 1.0, None, {}, {"fault.rotor": 9})  # rotor 9 does not exist
    row = run_task(bad.to_dict(), 120.0)
    assert row["status"] == "error" and row["run_index"] == 7
    assert "propeller" in row["error"].lower() or "rotor" in row["error"].lower()
    assert row["survived"] is None
    slow = sp.Run(8, "hover", 1, 60.0, None, {}, {})
    row = run_task(slow.to_dict(), 2.0)
    assert row["status"] == "timeout" and "timeout of 2 s" in row["error"]


def test_unknown_spec_is_a_one_line_cli_error(tmp_path, capsys):
    f = tmp_path / "s.toml"
    f.write_text('[sweep]\nscenario = "hover"\n[axes]\n"adaptive.eps" = [20000, 30000]\n')
    assert fcemu(["sweep", str(f), "--out", str(tmp_path / "o")]) != 0
    err = capsys.readouterr().err
    assert "the baseline law" in err and len(err.strip().splitlines()) == 1


def test_an_adaptive_axis_flies_through_the_eeprom_settings_image():
    """gamma and the clamps reach the firmware as settings (the rig's EEPROM image): the
    summary names the fields changed and the firmware's unit runs with their table."""
    from emulator.testbed.sweep.execute import settings_image
    from firmware import eeprom

    run = sp.Run(
        0,
        "fail-prop1-reversible-adaptive",
        1,
        19.0,
        None,
        {},
        {"adaptive.gamma": 0.5, "adaptive.lambda_max": 1.25},
    )
    image, changed = settings_image(run)  # the scenario names the adaptive controller
    assert changed == {"ada_gamma_q8": 128, "ada_lambda_max_q14": 20480}
    values = eeprom.parse_block(image[1:-2])
    assert (values["ada_gamma_q8"], values["ada_lambda_max_q14"]) == (128, 20480)
    assert values["ada_controller"] == 1 and eeprom.validate(values) == (eeprom.FIELD_NONE, "")
    row = run_task(run.to_dict(), 300.0)
    assert row["status"] == "ok", row["error"]
    assert json.loads(row["params"]) == changed
    assert row["adaptive_gamma"] == 0.5 and row["controller"] == "adaptive"
    bad = sp.Run(1, "fail-prop1-reversible-adaptive", 1, 19.0, None, {}, {"adaptive.abandon": 0})
    row = run_task(bad.to_dict(), 300.0)
    assert row["status"] == "error"
    assert "refuses ada_abandon_q14 = 0: abandon not above min" in row["error"]


def test_the_controller_axis_flies_the_law_it_names():
    import json

    run = sp.Run(3, "hover", 1, 2.0, None, {}, {"controller": "adaptive"})
    row = run_task(run.to_dict(), 120.0)
    assert row["status"] == "ok", row.get("error")
    assert row["controller"] == "adaptive"
    assert json.loads(row["summary_json"])["controller"] == "adaptive"  # the firmware's, flown


def test_the_law_axis_flies_the_law_it_names():
    import json

    run = sp.Run(4, "hover", 1, 2.0, None, {}, {"law": "thesis"})
    row = run_task(run.to_dict(), 120.0)
    assert row["status"] == "ok", row.get("error")
    assert row["law"] == "thesis"
    flown = json.loads(row["summary_json"])
    assert flown["law"] == "thesis"  # the firmware's settings field, read back after the flight
    assert "6.1/6.2" in flown["gain_set"]


def test_the_gain_axes_fly_through_the_firmwares_settings():
    import json

    params = {"baseline.gain_scale": 0.8, "settings.gain_roll_rate_pct": 90}
    run = sp.Run(5, "hover", 1, 1.0, None, {}, params)
    row = run_task(run.to_dict(), 300.0)
    assert row["status"] == "ok", row.get("error")
    assert row["baseline_gain_scale"] == 0.8 and row["settings_gain_roll_rate_pct"] == 90
    flown = json.loads(row["summary_json"])
    # read back from the firmware after the flight: every gain 80 % but roll rate 90 %
    gains = flown["gain_settings"]
    assert len(gains) == 27 and gains["gain_roll_rate_pct"] == 90
    assert {v for k, v in gains.items() if k != "gain_roll_rate_pct"} == {80}
    assert flown["params"] == gains  # the EEPROM's fields that differ from the factory's
    assert "gain_roll_rate_pct 90 %" in flown["gain_set"]
