"""Flight recordings: law trace naming and dtypes, raw serial capture round trip and checks."""

from __future__ import annotations

import numpy as np
import pytest

from emulator.testbed.flight.recording import (
    LawTraceRecorder,
    RawCaptureError,
    TrajectoryRecorder,
    file_digest,
    read_raw_capture,
    write_raw_capture,
)
from firmware.law.structs import LawInputs, LawOutputs, LawState


def test_law_trace_has_one_array_per_field_named_struct_dot_field(tmp_path):
    rec = LawTraceRecorder()
    for k in range(3):
        inp = LawInputs(gyro_roll=-k, stick_throttle=500 + k, pos_n_mm=-100000 * k)
        st = LawState(phi_q19=k << 20)
        out = LawOutputs(motor1=200 + k, phi_q12=-k)
        rec.append(1000 * k, inp, st, out, LawState(phi_q19=(k + 1) << 20))
    path = tmp_path / "law_trace.npz"
    rec.save(path)
    with np.load(path) as z:
        names = set(z.files)
        for cls, prefix in (
            (LawInputs, "LawInputs"),
            (LawState, "LawState"),
            (LawOutputs, "LawOutputs"),
        ):
            for fname, _ in cls.FIELDS:
                assert f"{prefix}.{fname}" in names
        assert z["LawInputs.gyro_roll"].dtype == np.int16
        assert z["LawOutputs.motor1"].dtype == np.uint8
        assert list(z["LawInputs.pos_n_mm"]) == [0, -100000, -200000]
        assert list(z["LawStateNext.phi_q19"]) == [1 << 20, 2 << 20, 3 << 20]
        assert list(z["cycle"]) == [0, 1000, 2000]


def test_law_trace_refuses_a_value_outside_its_c_type():
    rec = LawTraceRecorder()
    bad = LawOutputs()
    bad.motor1 = 300
    rec.append(0, LawInputs(), LawState(), bad, LawState())
    with pytest.raises(ValueError, match="motor1"):
        rec.arrays()


def test_raw_capture_round_trips_and_its_digest_is_the_file_digest(tmp_path):
    path = tmp_path / "serial_tx.hxraw"
    data = bytes(range(256)) * 3
    cycles = [10 * k for k in range(len(data))]
    digest = write_raw_capture(path, data, cycles, 20_000_000)
    cap = read_raw_capture(path)
    assert cap.data == data and cap.f_cpu_hz == 20_000_000
    assert list(cap.cycles) == cycles
    assert digest == file_digest(path)


def test_truncated_or_foreign_capture_is_reported_not_crashed_on(tmp_path):
    path = tmp_path / "c.hxraw"
    write_raw_capture(path, b"abc", [1, 2, 3], 20_000_000)
    blob = path.read_bytes()
    path.write_bytes(blob[:-1])
    with pytest.raises(RawCaptureError, match="bytes"):
        read_raw_capture(path)
    path.write_bytes(b"PNG....." + blob[8:])
    with pytest.raises(RawCaptureError, match="magic"):
        read_raw_capture(path)
    with pytest.raises(ValueError, match="timestamps"):
        write_raw_capture(path, b"ab", [1], 20_000_000)
    with pytest.raises(ValueError, match="decrease"):
        write_raw_capture(path, b"ab", [2, 1], 20_000_000)


def test_trajectory_rows_missing_columns_are_nan_and_unknown_columns_rejected():
    tr = TrajectoryRecorder()
    tr.append(t_s=0.0, pos_ned_m=(1.0, 2.0, 3.0))
    tr.append(t_s=0.01, pos_ned_m=(1.0, 2.0, 3.5), target_ned_m=(0.0, 0.0, -1.0))
    a = tr.arrays()
    assert a["pos_ned_m"].shape == (2, 3)
    assert np.isnan(a["target_ned_m"][0]).all() and a["target_ned_m"][1, 2] == -1.0
    with pytest.raises(KeyError, match="nope"):
        tr.append(t_s=1.0, nope=1.0)
