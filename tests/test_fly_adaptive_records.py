"""The adaptive trials' plumbing: scenarios, true effectiveness, adaptive summary fields, plots."""

from __future__ import annotations

import json

import numpy as np
import pytest

from emulator.testbed.cli import main as fcemu_main
from emulator.testbed.flight import runner
from emulator.testbed.flight.scenarios import (
    SCENARIOS,
    controller_of,
    get,
)
from emulator.testbed.flight.summary import adaptive_summary, fault_of
from firmware.law.adaptive_structs import AdaptiveOutputs
from tests.test_fly_runner import F_CPU, FakeBackend

FIGURE_TRIALS = (
    "fail-prop1", "fail-prop2", "fail-partial", "dist-x", "dist-y", "dist-z", "dist-roll",
    "dist-pitch", "dist-yaw5", "dist-yaw18", "transit-slow", "transit-fast",
)  # fmt: skip


def test_plant_configurations_and_adaptive_variants_are_listed():
    for k, opp in ((1, 4), (2, 5)):
        drop = get(f"fail-prop{k}-armdrop")
        assert drop.plant_config == "arm-drop" and drop.events[0].kind == "arm_drop"
        rev = get(f"fail-prop{k}-reversible")
        assert rev.plant_config == "reversible" and rev.reversible_rotor == opp
        assert rev.events == get(f"fail-prop{k}").events
    ptt = get("fail-prop1-partial-then-total")
    assert [(e.t_s, e.effectiveness) for e in ptt.events] == [(1.0, 0.5), (4.0, 0.0)]
    assert get("fail-prop1").plant_config == "hardware"
    for name in FIGURE_TRIALS:
        assert controller_of(get(f"{name}-adaptive")) == "adaptive"
        assert get(f"{name}-adaptive").events == get(name).events
    assert controller_of(get("transit-fast-adaptive-frozen")) == "adaptive-frozen"
    assert controller_of(get("fail-prop1")) == "baseline"


class _AdaptiveFake(FakeBackend):
    """The stand-in rig with a true effectiveness and a scripted adaptive law: rotor 1
    chosen from 0.1 s after the fault, lambda_hat_1 falling as exp(-2 t) after it."""

    def __init__(self, fault_abs_s: float, adaptive: bool) -> None:
        super().__init__()
        self.fault_abs_s = fault_abs_s
        self.adaptive = adaptive

    def rotor_effectiveness(self) -> tuple[float, ...]:
        lost = self._now / F_CPU >= self.fault_abs_s
        return (0.0 if lost else 1.0,) + (1.0,) * 5

    def adaptive_out(self):
        if not self.adaptive:
            return None
        dt = self._now / F_CPU - self.fault_abs_s
        lam1 = 1.0 if dt < 0 else float(np.exp(-2.0 * dt))
        rotor = 1 if dt >= 0.1 else 3
        return AdaptiveOutputs(
            lam_q14_1=round(lam1 * 16384), lam_q14_2=16384, lam_q14_3=16000,
            lam_q14_4=16384, lam_q14_5=16384, lam_q14_6=17000, rotor=rotor,
        )  # fmt: skip


def test_trajectory_and_adaptive_trace_record_truth_and_estimates(tmp_path):
    sc = get("fail-prop1")
    tf = sc.trial_start_s + 1.0
    res = runner.fly(_AdaptiveFake(tf, True), sc, seconds=tf + 3.0, seed=1)
    eff = res.trajectory["rotor_effectiveness_true"]
    t = res.trajectory["t_s"]
    assert np.all(eff[t < tf - 0.01, 0] == 1.0) and np.all(eff[t > tf + 0.01, 0] == 0.0)
    assert np.all(eff[:, 1:] == 1.0)
    files = runner.write_result(res, tmp_path / "a", plot=True)
    with np.load(files["adaptive_trace"]) as z:
        assert z["lambda_q14"].shape == (len(z["t_s"]), 6) and set(z["rotor"]) == {1, 3}
    s = json.loads(files["summary"].read_text())
    assert s["plant_config"] == "hardware" and s["lost_rotor"] == 1
    assert s["identified_rotor"] == 1
    assert s["identified_at_s"] == pytest.approx(0.1, abs=1.5 / 128)
    assert s["lambda_below_0_2_at_s"] == pytest.approx(np.log(5) / 2, abs=1.5 / 128)
    assert s["lambda_hat_final"][5] == pytest.approx(17000 / 16384)
    err = s["lambda_hat_abs_error_final"]  # truth (0, 1, 1, 1, 1, 1) at the end
    assert err[0] == pytest.approx(np.exp(-6.0), abs=0.01) and err[1] == 0.0
    assert err[2] == pytest.approx(1 - 16000 / 16384) and err[5] == pytest.approx(17000 / 16384 - 1)
    assert s["lambda_hat_mean_abs_error_final"] == pytest.approx(np.mean(err))
    # the baseline of the same flight: the fields are null, and the pair plots together
    base = runner.fly(_AdaptiveFake(tf, False), sc, seconds=tf + 3.0, seed=1)
    bfiles = runner.write_result(base, tmp_path / "b")
    bs = json.loads(bfiles["summary"].read_text())
    assert "adaptive_trace" not in bfiles
    assert bs["identified_rotor"] is None and bs["lambda_hat_final"] is None
    assert bs["lambda_hat_mean_abs_error_final"] is None
    other = runner.load_compared(tmp_path / "a", base)
    assert other.controller == "adaptive" and other.adaptive is not None
    files = runner.write_result(base, tmp_path / "c", plot=True, compare=[other])
    assert files["figure"].stat().st_size > 10_000
    with pytest.raises(ValueError, match="seed"):
        runner.load_compared(tmp_path / "a", runner.fly(FakeBackend(), sc, seconds=1.0, seed=2))


def _trace(t_rel, rotor, lam1, t0):
    n = len(t_rel)
    lam = np.full((n, 6), 16384, dtype=np.int32)
    lam[:, 0] = np.round(np.asarray(lam1) * 16384)
    return {"t_s": t0 + t_rel, "lambda_q14": lam, "rotor": np.asarray(rotor, dtype=np.int8)}


def test_identification_needs_the_rotor_held_with_its_lambda_low():
    sc = get("fail-prop1")
    t0 = sc.trial_start_s + 1.0
    t = np.arange(-64, 384) / 128.0
    lam1 = np.where(t < 0, 1.0, np.exp(-2.0 * np.clip(t, 0, None)))
    # chosen at 0.2 s but lambda_hat_1 only falls below 0.9 at ln(1/0.9)/2 = 0.053 s: 0.2 s
    r = np.where(t >= 0.2, 1, 2)
    s = adaptive_summary(sc, _trace(t, r, lam1, t0))
    assert s["identified_rotor"] == 1 and s["identified_at_s"] == pytest.approx(0.2, abs=1 / 128)
    # h(e) flickers between 1 and 4 every 0.1 s: never held 0.25 s, not identified
    flicker = np.where((t >= 0) & ((t * 10).astype(int) % 2 == 0), 1, 4)
    s = adaptive_summary(sc, _trace(t, flicker, lam1, t0))
    assert s["identified_rotor"] is None and s["identified_at_s"] is None
    # lambda_hat_1 stays at 1: chosen but never seen losing effectiveness
    s = adaptive_summary(sc, _trace(t, r, np.ones_like(t), t0))
    assert s["identified_rotor"] is None and s["lambda_below_0_2_at_s"] is None
    # dips below 0.2 and comes back above it before the end: counts from the last entry
    dip = np.where((t > 1.0) & (t < 1.2), 0.5, lam1)
    s = adaptive_summary(sc, _trace(t, r, dip, t0))
    assert s["lambda_below_0_2_at_s"] == pytest.approx(1.2, abs=1 / 128)
    assert adaptive_summary(sc, None)["lambda_hat_final"] is None


def test_the_fault_is_the_first_loss_and_its_weakest_rotor():
    assert fault_of(get("fail-partial")) == (1, 1.0)
    assert fault_of(get("fail-prop1-partial-then-total")) == (1, 1.0)
    assert fault_of(get("fail-prop2-armdrop")) == (2, 1.0)
    assert fault_of(get("dist-x")) is None
    assert len(SCENARIOS) == len(set(SCENARIOS))


def test_fcemu_fly_compare_needs_plot_and_a_run(tmp_path, capsys):
    args = ["fly", "--scenario", "fail-prop1", "--out", str(tmp_path / "x")]
    assert fcemu_main([*args, "--compare", str(tmp_path)]) != 0
    assert "add --plot" in capsys.readouterr().err
    assert fcemu_main([*args, "--plot", "--compare", str(tmp_path)]) != 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no summary.json" in err[0]
