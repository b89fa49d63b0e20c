"""Law replay: the unchanged law reproduces a recorded flight bit for bit; a changed gain is
located (first differing frame, size); variants and constants files are validated."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from emulator.testbed.cli import main as fcemu
from emulator.testbed.flight import runner
from emulator.testbed.flight.backend import RigBackend
from emulator.testbed.flight.scenarios import SCENARIOS, get
from emulator.testbed.sweep.law_variant import (
    LawVariantError,
    load_variant_law,
    named_overrides,
    overrides_from_file,
    scaled_gains,
)
from emulator.testbed.sweep.replay import ReplayError, load_trace, replay
from firmware import law_constants
from firmware.law import law_step


def _fly(name: str, seconds: float, tmp_path):
    sc = get(name)
    be = RigBackend(seed=1, sensor_noise=sc.sensor_noise)
    try:
        res = runner.fly(be, sc, seconds=seconds, seed=1)
    finally:
        be.close()
    out = tmp_path / name
    runner.write_result(res, out)
    return out


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    """A short hover past arming and take-off (the law in the air for ~1 s)."""
    return _fly("hover", 8.5, tmp_path_factory.mktemp("replay"))


def test_unchanged_law_reproduces_every_frame(flight, capsys):
    assert fcemu(["replay-law", str(flight)]) == 0
    out = capsys.readouterr().out
    n = len(load_trace(flight)["cycle"])
    assert f"identical: {n} frames" in out


def test_the_variant_mechanism_with_no_change_is_the_same_law(flight):
    step, _ = load_variant_law({})
    assert step is not law_step
    assert replay(load_trace(flight), step).identical


def test_one_changed_gain_is_located_with_the_size_of_the_difference(flight, tmp_path, capsys):
    f = tmp_path / "k.toml"
    f.write_text(f"K_ROLL_RATE = {law_constants.K_ROLL_RATE * 2}\n")
    arrays = load_trace(flight)
    res = replay(arrays, load_variant_law(overrides_from_file(f))[0])
    assert not res.identical
    k = res.first_frame
    assert k is not None and res.differing_frames() > 0
    # nothing differs before the first differing frame; at it, the roll command does
    assert res.outputs["cmd_pdot_q8"][:k].tolist() == arrays["LawOutputs.cmd_pdot_q8"][:k].tolist()
    assert res.out_diffs["cmd_pdot_q8"].max_abs > 0
    assert fcemu(["replay-law", str(flight), "--constants", str(f), "--plot"]) == 0
    out = capsys.readouterr().out
    assert f"first differing frame: {k} " in out
    assert "max |diff|" in out
    assert (flight / "replay_law.png").exists()


def test_gain_scale_variant_requantises_every_gain():
    o = named_overrides("gain-scale=1.5")
    assert o and all(n.startswith("K_") for n in o)
    k, s = o["K_ROLL_ANGLE"], o["K_ROLL_ANGLE_SHIFT"]
    nominal = law_constants.K_ROLL_ANGLE / 2**law_constants.K_ROLL_ANGLE_SHIFT
    assert k / 2**s == pytest.approx(1.5 * nominal, rel=1e-3)
    assert abs(k) <= 16384
    assert scaled_gains(1.0) == {} and named_overrides("nominal") == {}


@pytest.mark.parametrize(
    "content, suffix, words",
    [
        ("NOT_A_CONSTANT = 3\n", ".toml", "not a constant"),
        ('K_ROLL_RATE = "x"\n', ".toml", "must be an integer"),
        ('{"MIXERS": [1, 2]}', ".json", "list of"),
        ("K_ROLL_RATE = 3\n", ".txt", "use .toml"),
    ],
)
def test_bad_constants_files_are_refused(tmp_path, content, suffix, words):
    f = tmp_path / f"c{suffix}"
    f.write_text(content)
    with pytest.raises(LawVariantError, match=words):
        overrides_from_file(f)
    with pytest.raises(LawVariantError):
        named_overrides("turbo")


def test_a_full_copy_of_the_constants_module_changes_nothing(tmp_path):
    f = tmp_path / "law_constants.py"
    f.write_text(Path(law_constants.__file__).read_text())
    assert overrides_from_file(f) == {}


def test_a_capture_or_missing_trace_is_a_clear_error(tmp_path, capsys):
    cap = tmp_path / "serial_tx.hxraw"
    cap.write_bytes(b"HXRAWTX1")
    with pytest.raises(ReplayError, match="debug stream"):
        load_trace(cap)
    assert fcemu(["replay-law", str(tmp_path)]) != 0
    assert "no law_trace.npz" in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.parametrize("name", list(SCENARIOS))
def test_every_scenarios_trace_replays_identically(name, tmp_path):
    """Each scenario to 1.5 s past its trial start (its event, if any, is at 1 s)."""
    sc = get(name)
    run = _fly(name, sc.trial_start_s + 1.5, tmp_path)
    res = replay(load_trace(run), law_step)
    assert res.identical, {k: v.first_frame for k, v in res.out_diffs.items()}
    summary = json.loads((run / "summary.json").read_text())
    assert res.frames == summary["law_steps"] == len(np.load(run / "law_trace.npz")["cycle"])
