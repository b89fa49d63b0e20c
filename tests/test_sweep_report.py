"""``fcemu sweep-report`` on a made-up dataset: survival table, per-axis rows, stability maps."""

from __future__ import annotations

from emulator.testbed.cli import main as fcemu
from emulator.testbed.sweep.report import build_report
from emulator.testbed.sweep.store import Store


def _dataset(root):
    st = Store(root, "d", 12, "")
    i = 0
    for g in (0.5, 1.0, 2.0):
        for mass in (0.9, 1.1):
            for seed in (1, 2):
                crashed = g >= 2.0 or (g == 1.0 and mass == 1.1)
                st.add(
                    {
                        "run_index": i, "scenario": "dist-x", "controller": "baseline",
                        "seed": seed, "disturbance_g": g, "plant_mass_scale": mass,
                        "status": "ok", "error": None, "crashed": crashed, "survived": not crashed,
                        "max_tilt_deg": 20.0 * g, "max_position_error_m": g,
                        "settling_horizontal_s": None if crashed else 5.0 * g,
                    },
                    max_age_s=0.0,
                )  # fmt: skip
                i += 1
    st.add({"run_index": i, "scenario": "dist-x", "controller": "baseline", "status": "timeout",
            "error": "run exceeded the per-run timeout of 5 s", "survived": None}, max_age_s=0.0)  # fmt: skip


def test_report_tables_and_stability_maps(tmp_path):
    _dataset(tmp_path)
    rep = build_report(tmp_path, plot=True)
    surv = rep.survival.iloc[0]
    assert (surv["runs"], surv["failed"], surv["survived"]) == (13, 1, 6)
    assert surv["survival_rate"] == 0.5 and surv["not_airborne"] == 0
    m = rep.maps["disturbance_g"].set_index("value")["survival_rate"]
    assert m.to_dict() == {0.5: 1.0, 1.0: 0.5, 2.0: 0.0}
    by = rep.by_axis[rep.by_axis["axis"] == "plant_mass_scale"].set_index("value")
    assert by.loc[1.1, "survived"] == 2
    assert "run exceeded the per-run timeout" in rep.text
    assert "| 0.5 | 1 |  |" in rep.text  # baseline beside an (empty) adaptive column
    names = {p.name for p in rep.files}
    assert {"report.md", "survival.csv", "by_axis.csv", "stability_disturbance_g.png"} <= names
    assert "stability_disturbance_g_vs_plant_mass_scale.png" in names
    assert "distribution_plant_mass_scale.png" in names


def test_report_command_refuses_a_directory_without_results(tmp_path, capsys):
    assert fcemu(["sweep-report", str(tmp_path)]) != 0
    assert "no results" in capsys.readouterr().err


def test_report_with_two_laws_gives_each_its_own_survival_row_and_map_curve(tmp_path):
    st = Store(tmp_path, "d", 8, "")
    i = 0
    for law in ("hexamac", "thesis"):
        for g in (0.5, 1.0):
            for seed in (1, 2):
                crashed = law == "thesis" and g == 1.0
                st.add(
                    {
                        "run_index": i, "scenario": "dist-x", "controller": "baseline",
                        "law": law, "seed": seed, "disturbance_g": g, "status": "ok",
                        "error": None, "crashed": crashed, "max_tilt_deg": 20.0 * g,
                    },
                    max_age_s=0.0,
                )  # fmt: skip
                i += 1
    rep = build_report(tmp_path, plot=True)
    rates = rep.survival.set_index("law")["survival_rate"].to_dict()
    assert rates == {"hexamac": 1.0, "thesis": 0.5}
    m = rep.maps["disturbance_g"]
    thesis = m[m["flown"] == "baseline / thesis"].set_index("value")["survival_rate"]
    assert thesis.to_dict() == {0.5: 1.0, 1.0: 0.0}
    assert "baseline / hexamac" in rep.text and "distribution_law.png" not in rep.text
    assert "stability_disturbance_g_vs_law.png" in {p.name for p in rep.files}


def test_report_gives_survival_and_identification_time_against_gamma(tmp_path):
    """One part file per run, as a sweep writes them: a survivor's null ``crash`` and a
    crashed run's text still make one dataset; the gamma table counts per gamma."""
    st = Store(tmp_path, "d", 6, "")
    i = 0
    for gamma, crashed, ident, low in ((0.5, True, 0.4, None), (2.0, False, 0.2, 3.0),
                                       (4.0, False, None, 1.5)):  # fmt: skip
        for seed in (1, 2):
            st.add(
                {
                    "run_index": i, "scenario": "fail-prop1-reversible-adaptive",
                    "controller": "adaptive", "seed": seed, "adaptive_gamma": gamma,
                    "status": "ok", "error": None, "crashed": crashed, "survived": not crashed,
                    "crash": {"cause": "flip"} if crashed else None,
                    "crash_cause": "flip" if crashed else None,
                    "identified_rotor": None if ident is None else 1,
                    "identified_at_s": None if ident is None else ident + 0.01 * seed,
                    "lambda_below_0_2_at_s": low, "max_tilt_deg": 30.0,
                    "max_position_error_m": 2.0,
                },
                max_age_s=0.0,
            )  # fmt: skip
            i += 1
    rep = build_report(tmp_path, plot=True)
    assert "## Adaptive law: survival and identification time against gamma" in rep.text
    assert "| fail-prop1-reversible-adaptive | 0.5 | 2 | 0 | 0 | 2 | 0.415 | 0.42 |  |" in rep.text
    assert "| fail-prop1-reversible-adaptive | 2 | 2 | 2 | 1 | 2 | 0.215 | 0.22 | 3 |" in rep.text
    assert "| fail-prop1-reversible-adaptive | 4 | 2 | 2 | 1 | 0 |  |  | 1.5 |" in rep.text
    names = {p.name for p in rep.files}
    assert {"gamma.csv", "gamma.png"} <= names
