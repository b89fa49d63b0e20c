"""Flash-equivalence: the C law on the ATmega1284p (simavr) equals the Python law, bit for bit.

Every test compares every output field and every carried state field after
every step. Needs avr-gcc and simavr; without them the tests FAIL (not skip).
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

import firmware.law as law_module
from emulator.testbed.avr import equiv
from emulator.testbed.avr.build import F_CPU_HZ, avr_source_dir, build_harness
from emulator.testbed.avr.runner import AvrHarness
from emulator.testbed.avr.toolchain import ToolchainError
from emulator.testbed.cli import main as fcemu_main
from firmware import law_constants

pytestmark = pytest.mark.avr

REPO = Path(__file__).resolve().parent.parent
FRAME_CYCLES = F_CPU_HZ // law_constants.FRAME_HZ
BUDGET_FRACTION_NUM, BUDGET_FRACTION_DEN = 1, 4  # QUALITY.md: law step <= 25% of the frame


def _harness(**kw) -> AvrHarness:
    try:
        elf = build_harness(with_law=True, **kw)
    except ToolchainError as exc:
        pytest.fail(f"flash-equivalence toolchain unavailable: {exc}", pytrace=False)
    return AvrHarness(elf, max_cycles=10**12)


@pytest.fixture(scope="module")
def law() -> equiv.Law:
    return equiv.Law(law_module)


@pytest.fixture(scope="module")
def avr() -> Iterator[AvrHarness]:
    with _harness() as h:
        yield h


def check(law: equiv.Law, avr: AvrHarness, cases: list[equiv.Case]) -> equiv.EquivReport:
    report = equiv.EquivReport(frame_cycles=FRAME_CYCLES)
    equiv.compare(law, avr, cases, report)
    assert report.vectors == len(cases)
    assert report.mismatches == 0, equiv.format_report(report)
    return report


def test_harness_record_sizes_equal_the_python_layouts(avr, law):
    assert avr.info.have_law
    assert avr.info.sizeof_inputs == law.Inputs.SIZE
    assert avr.info.sizeof_state == law.State.SIZE
    assert avr.info.sizeof_outputs == law.Outputs.SIZE


def test_edge_vectors_are_equivalent(avr, law):
    cases = equiv.edge_cases(law)
    assert all(c.py_error is None for c in cases)
    check(law, avr, cases)


def test_random_vectors_are_equivalent(avr, law):
    check(law, avr, equiv.random_cases(law, 3000, seed=1))


@pytest.mark.slow
def test_100000_random_vectors_are_equivalent(avr, law):
    for part in range(10):
        check(law, avr, equiv.random_cases(law, 10_000, seed=1000 + part))


@pytest.fixture
def gains_restored(avr, law) -> Iterator[None]:
    """The shared harness and the Python law back to the designed gains afterwards."""
    yield
    equiv.designed_gains(law, avr)


def test_random_and_edge_vectors_are_equivalent_with_non_default_gain_sets(
    avr, law, gains_restored
):
    sets = equiv.gain_sets(law.n_gains, n_random=2, seed=11)
    assert [n for n, _ in sets] == ["designed", "seed 11#0", "seed 11#1", "0/200", "200/0"]
    for name, pcts in sets[1:]:
        res = equiv.set_gain_set(law, avr, name, pcts, None)
        assert res.equal, (res.python_table, res.avr_table)
        designed = law_module.gains_for([100] * law.n_gains)
        assert list(res.python_table.values()) != list(designed.values())  # not the design
        cases = equiv.random_cases(law, 600, seed=5, source=f"random {name}")
        cases += equiv.edge_cases(law, source=f"edge {name}")
        assert all(c.py_error is None for c in cases)
        check(law, avr, cases)


def test_the_check_sees_the_gain_table(avr, law, gains_restored):
    # the AVR flies the 0/200 edge set, the Python law the designed gains: caught
    _, edge = equiv.gain_sets(law.n_gains, 0)[1]
    avr.set_gains(edge)
    law.set_gains([100] * law.n_gains)
    report = equiv.EquivReport(frame_cycles=FRAME_CYCLES)
    equiv.compare(law, avr, equiv.random_cases(law, 300, seed=3), report)
    assert report.mismatches > 0
    diffs = {d.field for d in report.first_mismatch.diffs}
    assert diffs & {"cmd_pdot_q8", "cmd_qdot_q8", "cmd_rdot_q8", "cmd_az_q8", "motor1"}


def test_a_gain_over_200_is_refused_by_the_avr_and_changes_nothing(avr, law, gains_restored):
    from emulator.testbed.avr.runner import HarnessRefused

    half = [50] * law.n_gains
    img, _ = avr.set_gains(half)
    with pytest.raises(HarnessRefused, match="bad argument"):
        avr.set_gains([100] * (law.n_gains - 1) + [201])
    assert avr.set_gains(half)[0] == img == law_module.gains_for(half).to_bytes()


def test_random_vectors_reach_every_mode(law):
    modes = {c.py_out.mode for c in equiv.random_cases(law, 3000, seed=1) if c.py_out}
    modes |= {c.py_out.mode for c in equiv.edge_cases(law) if c.py_out}
    assert modes >= {
        law_module.MODE_OFF,
        law_module.MODE_GROUND,
        law_module.MODE_ATTITUDE,
        law_module.MODE_ALT_HOLD,
        law_module.MODE_POSITION,
    }


def test_worst_case_law_step_fits_a_quarter_of_the_frame(avr, law):
    report = check(law, avr, equiv.random_cases(law, 1000, seed=7) + equiv.edge_cases(law))
    assert report.cycles_max * BUDGET_FRACTION_DEN <= FRAME_CYCLES * BUDGET_FRACTION_NUM


# ---------------------------------------------------------------- traces


def scripted_flight(law: equiv.Law, frames: int = 1200) -> list[dict[str, int]]:
    """Inputs of a scripted flight, one dict per frame: arm, take off, attitude steps,
    altitude hold, position hold with a transit, a propeller failure (mixer switch), land.

    Not a closed loop (the plant is not involved); the sensors follow a simple
    pattern, so every branch of the law sees realistic-looking sequences.
    """
    rows = []
    for k in range(frames):
        t = k / law_constants.FRAME_HZ
        phase = k * 8 // frames
        wobble = (k * 37) % 61 - 30
        row = {f.name: 0 for f in law.input_fields}
        row.update(
            gyro_roll=wobble * 3,
            gyro_pitch=-wobble * 2,
            gyro_yaw=wobble,
            acc_x=wobble * 5,
            acc_y=-wobble * 4,
            acc_z=wobble,
            pressure=6000 - min(k, 600),
            pressure_ground=6000,
            battery_mv=16000 - k,
            motors_running=1 if phase >= 1 else 0,
            in_air=1 if 2 <= phase <= 6 else 0,
            stick_throttle=600 if phase == 2 else 500,
            stick_roll=400 if phase == 3 and int(t) % 2 else 0,
            stick_pitch=-400 if phase == 3 and not int(t) % 2 else 0,
            stick_yaw=300 if phase == 3 else 0,
            alt_hold=1 if phase >= 4 else 0,
            pos_valid=1 if phase in (5, 6) else 0,
            pos_n_mm=k * 3,
            pos_e_mm=-k * 2,
            pos_d_mm=-1000 - wobble,
            target_n_mm=4000 if phase == 6 else 0,
            target_e_mm=2000 if phase == 6 else 0,
            target_d_mm=-2000 if phase == 6 else -1000,
            transit_xy_mm_s=2850 if phase == 6 else 0,
            transit_z_mm_s=1000 if phase == 6 else 0,
            mixer_select=2 if k == frames * 6 // 8 else 0,
        )
        rows.append(row)
    return rows


def test_scripted_flight_trace_written_as_csv_replays_equivalently(avr, law, tmp_path):
    rows = scripted_flight(law)
    path = tmp_path / "law_trace.csv"
    names = [equiv.INPUTS_PREFIX + f.name for f in law.input_fields]
    names += [equiv.STATE_PREFIX + f.name for f in law.state_fields]
    first_state = law.reset().values()
    lines = [",".join(names)]
    for r in rows:  # state columns of later rows are ignored by the replay
        lines.append(",".join(str(v) for v in [*r.values(), *first_state]))
    path.write_text("\n".join(lines) + "\n")
    cases = equiv.trace_cases(law, path)
    assert len(cases) == len(rows) and all(c.carried for c in cases[1:])
    assert {c.py_out.mode for c in cases} == {0, 1, 2, 3, 4}
    check(law, avr, cases)


def fly(scenario: str, seconds: float | None, out: Path) -> Path:
    """Fly ``scenario`` with ``fcemu fly`` (for ``seconds``, or its whole length); its trace."""
    cmd = [sys.executable, "-m", "emulator", "fly", "--scenario", scenario, "--out", str(out)]
    if seconds is not None:
        cmd += ["--seconds", str(seconds)]
    res = subprocess.run([*cmd, "--quiet"], capture_output=True, text=True, cwd=REPO)
    if res.returncode != 0:
        pytest.fail(
            f"could not produce a law trace: fcemu fly --scenario {scenario} failed: "
            f"{(res.stderr or res.stdout).strip()[-800:]}",
            pytrace=False,
        )
    trace = out / "law_trace.npz"
    assert trace.exists(), f"fcemu fly wrote no {trace}"
    return trace


def flown_cases(
    law: equiv.Law, scenario: str, seconds: float | None, tmp: Path
) -> list[equiv.Case]:
    trace = fly(scenario, seconds, tmp / scenario)
    try:
        return equiv.trace_cases(law, trace, name=scenario)
    except equiv.TraceError as exc:
        pytest.fail(
            f"fcemu fly --scenario {scenario} wrote an unusable law trace: {exc}", pytrace=False
        )


def test_flown_hover_trace_replays_equivalently(avr, law, tmp_path):
    # 8 s: boot, calibration, arming and take-off (the hover scenario's first phases)
    cases = flown_cases(law, "hover", 8.0, tmp_path)
    assert any(c.inputs.in_air for c in cases), (
        "fcemu fly --scenario hover wrote a law trace that never leaves the ground: "
        "the flight part of the law was not checked"
    )
    check(law, avr, cases)


def scenario_names() -> list[str]:
    res = subprocess.run(
        [sys.executable, "-m", "emulator", "scenarios", "--names"],
        capture_output=True,
        text=True,
        cwd=REPO,
    )
    if res.returncode != 0:
        return []
    return [line.strip() for line in res.stdout.splitlines() if line.strip()]


@pytest.mark.slow
def test_every_scenario_trace_replays_equivalently(avr, law, tmp_path):
    """Every scenario of `fcemu scenarios`, flown for its whole length, replays equivalently."""
    names = scenario_names()
    assert names, "fcemu scenarios listed no scenario"
    for name in names:
        check(law, avr, flown_cases(law, name, None, tmp_path))


def test_recorded_traces_in_the_tree_replay_equivalently(avr, law):
    """Every law trace already under runs/ (from `fcemu fly`) replays equivalently.

    With no recorded run the flown traces above stand in; this test then says so.
    """
    runs = REPO / "runs"
    traces = equiv.find_traces([runs]) if runs.is_dir() and any(runs.rglob("law_trace.*")) else []
    if not traces:
        pytest.skip(
            "no recorded runs/*/law_trace.npz in this tree (flown traces are checked above)"
        )
    for t in traces:
        check(law, avr, equiv.trace_cases(law, t))


def test_trace_without_an_input_column_is_refused(law, tmp_path):
    path = tmp_path / "law_trace.csv"
    path.write_text("LawInputs.gyro_roll\n1\n")
    with pytest.raises(equiv.TraceError, match="no column"):
        equiv.trace_cases(law, path)


# ---------------------------------------------------------------- the check can fail


def test_an_altered_c_constant_is_caught(law):
    flipped = law_constants.GYRO_TO_RATE_Q12 ^ 1
    with _harness(constant_overrides={"GYRO_TO_RATE_Q12": flipped}) as bad:
        report = equiv.EquivReport(frame_cycles=FRAME_CYCLES)
        equiv.compare(law, bad, equiv.random_cases(law, 300, seed=3), report)
    assert report.mismatches > 0
    m = report.first_mismatch
    assert m is not None and m.diffs
    text = equiv.format_report(report)
    assert "first mismatch" in text
    assert re.search(r"Law(Outputs|State)\.\w+: python -?\d+, avr -?\d+", text)
    assert "inputs: gyro_roll=" in text and "avr outputs:" in text


# ---------------------------------------------------------------- the command


def test_fcemu_equiv_json_reports_vectors_mismatches_and_cycles(capsys):
    assert fcemu_main(["equiv", "--vectors", "200", "--no-edge", "--json", "--law", "hexamac"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["law"] == "hexamac"
    # the designed gains, one seeded random gain set and the two 0/200 edge sets
    assert rep["vectors"] == 4 * 200 and rep["mismatches"] == 0
    sets = rep["gain_sets"]
    assert [g["name"] for g in sets] == ["designed", "seed 19#0", "0/200", "200/0"]
    assert all(g["tables_equal"] and g["set_gains_cycles"] > 0 for g in sets)
    assert set(sets[2]["pcts"]) == {0, 200} and len(set(sets[1]["pcts"])) > 2
    assert [s["name"] for s in rep["sources"]] == [
        "random", "random, gains seed 19#0", "random, gains 0/200", "random, gains 200/0"
    ]  # fmt: skip
    assert 0 < rep["cycles_per_step"]["mean"] <= rep["cycles_per_step"]["max"]
    assert rep["frame_cycles"] == FRAME_CYCLES
    assert rep["first_mismatch"] is None


def test_fcemu_equiv_bad_trace_path_is_a_one_line_error(capsys, tmp_path):
    assert fcemu_main(["equiv", "--trace", str(tmp_path / "missing")]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("fcemu equiv: error:") and "\n" not in err


def test_c_header_constants_equal_the_python_constants():
    """firmware/avr/law_constants.h is the generated twin of firmware/law_constants.py."""
    text = (avr_source_dir() / "law_constants.h").read_text()
    scalars = dict(re.findall(r"^#define (\w+) \((-?\d+)L?\)", text, re.M))
    arrays = {
        name: [int(v) for v in re.findall(r"-?\d+", body)]
        for name, body in re.findall(r"^#define (\w+)_INIT \{(.*?)\}", text, re.M | re.S)
    }
    py = {k: v for k, v in vars(law_constants).items() if k.isupper()}
    stale = []
    for name, value in py.items():
        if isinstance(value, int):
            if int(scalars.get(name, "nan") if name in scalars else -(2**63)) != value:
                stale.append(name)
        elif isinstance(value, tuple) and arrays.get(name) != list(value):
            stale.append(name)
    assert not stale, (
        f"law_constants.h is stale for {stale[:5]}: run python3 -m firmware.design --c-header"
    )


# ---------------------------------------------------------------- the thesis law (issue 18)


@pytest.fixture(scope="module", params=["thesis", "thesis-printed"])
def thesis_pair(request) -> Iterator[tuple[equiv.Law, AvrHarness]]:
    """(the law, its AVR build) of each thesis law (firmware.law.laws)."""
    from firmware.law.laws import LAW_NAMES, law_module_for

    law = equiv.Law(law_module_for(LAW_NAMES.index(request.param)))
    with _harness(law=request.param) as h:
        yield law, h


@pytest.fixture(scope="module")
def thesis_law() -> equiv.Law:
    from firmware.law.laws import LAW_THESIS, law_module_for

    return equiv.Law(law_module_for(LAW_THESIS))


@pytest.fixture(scope="module")
def thesis_avr() -> Iterator[AvrHarness]:
    with _harness(law="thesis") as h:
        yield h


def test_thesis_law_random_and_edge_vectors_are_equivalent_on_its_own_build(thesis_pair):
    law, avr = thesis_pair
    cases = equiv.random_cases(law, 1500, seed=1) + equiv.edge_cases(law)
    assert all(c.py_error is None for c in cases)
    report = check(law, avr, cases)
    assert report.cycles_max * BUDGET_FRACTION_DEN <= FRAME_CYCLES * BUDGET_FRACTION_NUM
    # and with a seeded random gain set and an edge set: percentages of its own design
    try:
        for name, pcts in equiv.gain_sets(law.n_gains, 1, seed=13)[1:3]:
            assert equiv.set_gain_set(law, avr, name, pcts, None).equal
            check(law, avr, equiv.random_cases(law, 500, seed=2, source=name))
    finally:
        equiv.designed_gains(law, avr)


def test_thesis_law_scripted_flight_through_every_mode_is_equivalent(thesis_avr, thesis_law):
    rows = scripted_flight(thesis_law)
    state = thesis_law.reset()
    cases = []
    for i, r in enumerate(rows):
        case = equiv.Case("scripted", i, thesis_law.Inputs(**r), state, carried=i > 0)
        thesis_law.run(case)
        cases.append(case)
        state = case.py_state
    assert {c.py_out.mode for c in cases} == {0, 1, 2, 3, 4}
    check(thesis_law, thesis_avr, cases)


def test_the_hexamac_build_is_not_equivalent_to_the_thesis_law(avr, thesis_law):
    # the two builds really differ: the check of one law against the other's C fails
    report = equiv.EquivReport(frame_cycles=FRAME_CYCLES)
    equiv.compare(thesis_law, avr, equiv.random_cases(thesis_law, 300, seed=4), report)
    assert report.mismatches > 0


def test_fcemu_equiv_checks_every_law_by_default(capsys):
    assert fcemu_main(["equiv", "--vectors", "100", "--no-edge", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert set(rep["laws"]) == {"hexamac", "thesis", "thesis-printed"}
    assert rep["vectors"] == 3 * 4 * 100 and rep["mismatches"] == 0  # 4 gain sets per law
    assert all(r["vectors"] == 400 and r["mismatches"] == 0 for r in rep["laws"].values())
    assert all(len(r["gain_sets"]) == 4 for r in rep["laws"].values())


def test_fcemu_equiv_text_report_names_the_gain_sets(capsys):
    argv = ["equiv", "--vectors", "50", "--no-edge", "--law", "thesis", "--gain-sets", "2",
            "--gain-seed", "5", "--quiet"]  # fmt: skip
    assert fcemu_main(argv) == 0
    out = capsys.readouterr().out
    assert "random, gains seed 5#1" in out and "random, gains 200/0" in out
    assert "gain sets (table on both sides, law_set_gains cycles): designed (equal," in out
    assert "equivalent: every output and every carried state field equal" in out


@pytest.mark.parametrize("law", ["thesis", "thesis-printed"])
def test_thesis_c_header_constants_equal_the_thesis_python_constants(law):
    import importlib

    from emulator.testbed.avr.build import LAW_HEADERS
    from firmware.law.laws import CONSTANTS_MODULES, LAW_NAMES

    consts = importlib.import_module(CONSTANTS_MODULES[LAW_NAMES.index(law)])
    text = (avr_source_dir() / LAW_HEADERS[law]).read_text()
    scalars = {k: int(v) for k, v in re.findall(r"^#define (\w+) \((-?\d+)L?\)", text, re.M)}
    py = {k: v for k, v in vars(consts).items() if k.isupper() and isinstance(v, int)}
    assert py and {k: scalars.get(k) for k in py} == py
