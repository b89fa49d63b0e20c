"""The results dataset: atomic part files, resume set, unified reading, refusal of a foreign sweep."""

from __future__ import annotations

import pytest

from emulator.testbed.sweep.store import Store, StoreError, part_files, read_pandas, read_table


def _row(i: int, **kw):
    return {
        "run_index": i,
        "scenario": "hover",
        "status": "ok",
        "crashed": False,
        "max_tilt_deg": 1.0 * i,
        **kw,
    }


def test_rows_are_written_as_complete_part_files_and_read_back_once_per_run(tmp_path):
    st = Store(tmp_path, "abc", 4, "[sweep]\n")
    st.add(_row(0, plant_crashed_at_s=None, extra_field=3), max_age_s=0.0)
    st.add(_row(1, plant_crashed_at_s=12.5, extra_field=None, error="boom"), max_age_s=0.0)
    st.add(_row(3), max_age_s=1e9)  # buffered
    assert len(part_files(tmp_path)) == 2
    st.flush()
    assert len(part_files(tmp_path)) == 3
    assert not list((tmp_path / "rows").glob(".*tmp"))
    assert Store(tmp_path, "abc", 4, "").done() == {0, 1, 3}
    df = read_pandas(tmp_path)
    assert list(df["run_index"]) == [0, 1, 3]
    assert df["plant_crashed_at_s"].tolist()[1] == 12.5  # null-only batch unified with float
    assert read_table(tmp_path).num_rows == 3


def test_a_directory_of_another_sweep_is_refused(tmp_path):
    Store(tmp_path, "abc", 1, "")
    with pytest.raises(StoreError, match="different sweep file"):
        Store(tmp_path, "xyz", 1, "")


def test_an_empty_directory_has_no_results(tmp_path):
    with pytest.raises(StoreError, match="no results"):
        read_table(tmp_path)
