"""Same scenario and seed give byte-identical serial captures; another seed does not.

Short flights on the full rig (firmware, board, plant): 5 s of the hover
scenario covers boot, calibration and arming, with
the debug stream and the vision link running.
"""

from __future__ import annotations

import pytest

from emulator.testbed.flight import runner
from emulator.testbed.flight.recording import file_digest, read_raw_capture
from emulator.testbed.flight.scenarios import get

backend = pytest.importorskip("emulator.testbed.flight.backend")

SECONDS = 5.0


def _digest(tmp_path, name: str, seed: int) -> tuple[str, dict]:
    be = backend.RigBackend(seed=seed)
    try:
        res = runner.fly(be, get("hover"), seconds=SECONDS, seed=seed)
    finally:
        be.close()
    files = runner.write_result(res, tmp_path / name)
    assert res.summary["serial_sha256"] == file_digest(files["serial"])
    return res.summary["serial_sha256"], res.summary


def test_same_scenario_and_seed_give_byte_identical_captures(tmp_path):
    d1, s1 = _digest(tmp_path, "a", 5)
    d2, _ = _digest(tmp_path, "b", 5)
    assert d1 == d2
    cap = read_raw_capture(tmp_path / "a" / "serial_tx.hxraw")
    # the capture holds the debug stream the in-process ground station subscribed to
    assert cap.data.count(b"#bD") >= 50
    assert s1["law_steps"] > 0 and s1["vision_frames"] > 0
    d3, _ = _digest(tmp_path, "c", 6)
    assert d3 != d1  # the seed reaches the bytes (sensor noise is in the debug stream)
