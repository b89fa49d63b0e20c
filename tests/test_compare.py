"""``fcgs compare``: two runs (summary, trajectory, debug stream) or two captures; and
``fcemu fly --plant-variation`` (the run it compares against)."""

from __future__ import annotations

import json

import pytest

from emulator.testbed.cli import main as fcemu
from ground_station.cli import main as fcgs


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    d = tmp_path_factory.mktemp("cmp")
    a, b = d / "a", d / "b"
    assert (
        fcemu(
            [
                "fly",
                "--scenario",
                "hover",
                "--seconds",
                "4",
                "--seed",
                "1",
                "--out",
                str(a),
                "--quiet",
            ]
        )
        == 0
    )
    assert fcemu(["fly", "--scenario", "hover", "--seconds", "4", "--seed", "1", "--out", str(b), "--quiet",
                  "--plant-variation", "3"]) == 0  # fmt: skip
    return a, b


def test_plant_variation_is_recorded_and_changes_the_plant_not_the_law(runs):
    a, b = runs
    sa = json.loads((a / "summary.json").read_text())
    sb = json.loads((b / "summary.json").read_text())
    assert "plant_params" not in sa
    assert sb["plant_variation_seed"] == 3 and abs(sb["plant_params"]["mass_kg"] / 2.15 - 1) <= 0.1
    assert sa["law_steps"] == sb["law_steps"]


def test_a_run_compared_with_itself_is_identical(runs, capsys):
    a, _ = runs
    assert fcgs(["compare", str(a), str(a)]) == 0
    out = capsys.readouterr().out
    assert "never parts" in out and "identical on all 32 channels" in out


def test_two_runs_show_their_differences_and_plot(runs, tmp_path, capsys):
    a, b = runs
    png = tmp_path / "cmp.png"
    assert fcgs(["compare", str(a), str(b), "--plot", str(png)]) == 0
    out = capsys.readouterr().out
    assert "plant_params.mass_kg" in out
    assert "max |B - A|" in out and "identical on all" not in out
    assert png.stat().st_size > 1000


def test_two_captures_compare_their_debug_streams(runs, capsys):
    a, b = runs
    assert fcgs(["compare", str(a / "serial_tx.hxraw"), str(b / "serial_tx.hxraw")]) == 0
    out = capsys.readouterr().out
    assert "DebugOut rows" in out and "summary:" not in out


def test_a_missing_run_is_a_one_line_error(tmp_path, capsys):
    assert fcgs(["compare", str(tmp_path / "nope"), str(tmp_path)]) != 0
    assert "no such file" in capsys.readouterr().err
