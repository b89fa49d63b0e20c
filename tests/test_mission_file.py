"""Mission files: what ``vision.mission.load_mission`` accepts, and one-line errors for the rest."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from vision.mission import CIRCUIT, MissionError, load_mission

ROOT = Path(__file__).resolve().parents[1]

CIRCUIT_FILE = ROOT / "docs" / "missions" / "circuit.toml"


def test_the_circuit_file_of_the_docs_is_the_built_in_circuit():
    assert load_mission(CIRCUIT_FILE) == CIRCUIT
    assert len(CIRCUIT.legs) == 15


def test_json_and_the_mission_table_form_are_accepted(tmp_path: Path):
    p = tmp_path / "m.json"
    p.write_text(json.dumps({"mission": {"repeats": 2}, "sites": [{"north_m": 1, "east_m": 0}]}))
    m = load_mission(p)
    assert m.repeats == 2 and m.sites[0].name == "site 1" and m.sites[0].north_m == 1.0


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("repeats = 2\n", "sites: at least one landing site is needed"),
        ("speed = 1\n[[sites]]\nnorth_m = 0\neast_m = 0\n", "speed: unknown field"),
        ("[[sites]]\nnorth_m = 0\n", "sites[0]: missing east_m"),
        ("[[sites]]\nnorth_m = 0\neast_m = 0\nup_m = 1\n", "sites[0].up_m: unknown field"),
        ("[[sites]]\nnorth_m = 40\neast_m = 0\n", "sites[0].north_m: must be in -30..30"),
        ('height_m = "high"\n[[sites]]\nnorth_m = 0\neast_m = 0\n', "height_m: must be a number"),
        ("repeats = 1.5\n[[sites]]\nnorth_m = 0\neast_m = 0\n", "repeats: must be a whole"),
        ("ground_s = 3\n[[sites]]\nnorth_m = 0\neast_m = 0\n", "ground_s: must be in 0..2"),
        ("transit_xy_m_s = nan\n[[sites]]\nnorth_m = 0\neast_m = 0\n", "must be finite"),
        ("sites = 3\n", "sites: must be a list of sites"),
        ("height_m = = 1\n", "not valid TOML"),
    ],
)
def test_bad_mission_files_are_refused_with_the_field_and_the_reason(
    tmp_path: Path, text: str, message: str
):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(MissionError) as exc:
        load_mission(p)
    assert message in str(exc.value)
    assert str(exc.value).startswith(str(p)) and "\n" not in str(exc.value)


def test_a_missing_file_is_one_line():
    with pytest.raises(MissionError, match="cannot read"):
        load_mission("/nonexistent/circuit.toml")


def test_fcgs_mission_with_a_bad_file_exits_1_with_one_line_before_opening_anything(
    tmp_path: Path,
):
    p = tmp_path / "bad.json"
    p.write_text('{"sites": [{"north_m": 0}]}')
    r = subprocess.run(
        [sys.executable, "-m", "ground_station", "mission", "/nonexistent/port", str(p)]
        + ["--camera", "127.0.0.1:9"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 1
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "sites[0]: missing east_m" in lines[0]
    assert "Traceback" not in r.stderr


def test_mission_figures_draw_the_top_view_and_the_estimates(tmp_path: Path):
    import numpy as np

    from emulator.testbed.flight.mission_plots import mission_figures

    t = np.linspace(0.0, 10.0, 1281)
    pos = np.stack([2.0 * t / 10.0, 0.1 * np.sin(t), -0.2 - np.minimum(t, 1.0)], axis=1)
    traj = {"t_s": t, "pos_ned_m": pos}
    est = {"t_s": t[::2], "pos_ned_m": pos[::2] + 0.01, "flags": np.ones(len(t[::2]), int)}
    summary = {"touchdown_s": [5.0, 9.0], "touchdown_errors_m": [0.05, 0.07]}
    top, time_ = tmp_path / "m.png", tmp_path / "e.png"
    mission_figures(traj, est, summary, CIRCUIT.sites, "title", top, time_)
    for p in (top, time_):
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 10_000
