"""The sweep file: validation with one-line errors, deterministic expansion, plant draws."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import pytest

from emulator.testbed.flight.scenarios import get
from emulator.testbed.sweep import spec as sp
from emulator.testbed.sweep.execute import apply_axes, base_row, plant_params
from emulator.testbed.sweep.variation import GROUPS, draw_params
from plant.params import HEXA_XL


def _spec(tmp_path: Path, text: str) -> sp.SweepSpec:
    f = tmp_path / "s.toml"
    f.write_text(text)
    return sp.load(f)


def _error(tmp_path: Path, text: str) -> str:
    with pytest.raises(sp.SpecError) as exc:
        _spec(tmp_path, text)
    msg = str(exc.value)
    assert "\n" not in msg
    return msg


def test_grid_expands_scenarios_times_combinations_times_samples(tmp_path):
    s = _spec(
        tmp_path,
        """
[sweep]
scenarios = ["dist-x", "dist-y"]
samples = 2
[axes]
"disturbance.g" = [0.5, 1.0, 1.5]
"fault.rotor" = [1, 4]
""",
    )
    runs = s.runs()
    assert len(runs) == 2 * 3 * 2 * 2
    assert [r.index for r in runs] == list(range(len(runs)))
    assert {r.scenario for r in runs[:12]} == {"dist-x"}
    combos = {(r.scenario, r.params["disturbance.g"], r.params["fault.rotor"]) for r in runs}
    assert len(combos) == 12
    assert len({r.seed for r in runs}) == len(runs)  # derived noise seeds all differ
    assert all(r.plant_variation_seed is not None for r in runs)  # variation on by default


def test_a_run_depends_only_on_the_sweep_seed_and_its_index(tmp_path):
    small = _spec(tmp_path, '[sweep]\nscenario = "hover"\nsampling = "random"\nsamples = 5\nseed = 9\n'
                  '[axes]\n"plant.mass" = {min = 0.8, max = 1.2}\n')  # fmt: skip
    big = dataclasses.replace(small, samples=500)
    assert [big.run(i) for i in range(5)] == small.runs()
    again = sp.from_dict({"sweep": {"scenario": "hover", "sampling": "random", "samples": 5, "seed": 10},
                          "axes": {"plant": {"mass": {"min": 0.8, "max": 1.2}}}}, Path("x.toml"))  # fmt: skip
    assert again.run(0) != small.run(0)
    assert all(0.8 <= r.params["plant.mass"] <= 1.2 for r in small.runs())


def test_adaptive_axes_become_the_settings_fields_in_their_units(tmp_path):
    from emulator.testbed.sweep.spec import adaptive_settings

    s = _spec(
        tmp_path,
        '[sweep]\nscenario = "fail-prop1-reversible-adaptive"\n[axes]\n"adaptive.gamma" = [0.5, 4]\n'
        '"adaptive.eps" = [21079.4]\n"adaptive.lambda_max" = [1.25]\n'
        '"adaptive.abandon" = [0.2]\n',
    )
    got = [adaptive_settings(r.params) for r in s.runs()]
    assert got == [
        {
            "ada_gamma_q8": g,
            "ada_eps_ru": 659,
            "ada_lambda_max_q14": 20480,
            "ada_abandon_q14": 3277,
        }
        for g in (128, 1024)
    ]


def test_explicit_seed_axis_gives_the_noise_seed(tmp_path):
    s = _spec(tmp_path, '[sweep]\nscenario = "hover"\n[axes]\nseed = [3, 4]\n')
    assert [r.seed for r in s.runs()] == [3, 4]
    assert all("seed" not in r.params for r in s.runs())


@pytest.mark.parametrize(
    "text, words",
    [
        ('[sweep]\nscenario = "nope"\n', ["unknown scenario 'nope'", "hover"]),
        ('[sweep]\nscenario = "hover"\n[axes]\nwind = [1]\n', ["axes.wind", "unknown axis"]),
        (
            '[sweep]\nscenario = "hover"\n[axes]\n"fault.rotor" = [7]\n',
            ["fault.rotor", "outside 1..6"],
        ),
        ('[sweep]\nscenario = "hover"\n[axes]\n"disturbance.g" = [1]\n', ["'hover'", "dist-x"]),
        ('[sweep]\nscenario = "hover"\n[axes]\n"transit.speed_m_s" = [1]\n', ["transit-slow"]),
        (
            '[sweep]\nscenario = "hover"\n[axes]\ncontroller = ["fuzzy"]\n',
            ["not one of", "adaptive"],
        ),
        (
            '[sweep]\nscenario = "hover"\n[axes]\n"adaptive.gamma" = [0.5, 2]\n',
            ["axes.adaptive.gamma", "the baseline law", "controller adaptive"],
        ),
        (
            '[sweep]\nscenario = "fail-prop1-reversible-adaptive"\n[axes]\n"adaptive.gamma" = [2, 20]\n',
            ["axes.adaptive.gamma", "20 1/s is ada_gamma_q8 5120", "1..4096", "0.00390625..16"],
        ),
        (
            '[sweep]\nscenario = "fail-prop1-reversible-adaptive"\n[axes]\n"adaptive.eps" = [1]\n',
            ["axes.adaptive.eps", "ada_eps_ru 0", "1..32767"],
        ),
        (
            '[sweep]\nscenario = "fail-prop1-reversible-adaptive"\n[axes]\n'
            '"adaptive.lambda_min" = [0, 0.2]\n',
            ["lambda_min = 0.2", "refuses ada_abandon_q14: abandon not above min"],
        ),
        (
            '[sweep]\nscenario = "hover"\n[axes]\ncontroller = ["baseline", "adaptive"]\n'
            '"adaptive.abandon" = [0.1]\n',
            ["axes.adaptive.abandon", "the baseline law"],
        ),
        ('[sweep]\nscenario = "hover"\n[axes]\nlaw = ["lqr"]\n', ["not one of", "thesis"]),
        (
            '[sweep]\nscenario = "hover"\n[axes]\n"baseline.gain_scale" = [2.5]\n',
            ["axes.baseline.gain_scale", "outside 0..2"],
        ),
        (
            '[sweep]\nscenario = "hover"\n[axes]\nsettings.gain_roll_rate_pct = [80, 201]\n',
            ["axes.settings.gain_roll_rate_pct", "outside 0..200"],
        ),
        (
            '[sweep]\nscenario = "hover"\n[axes]\nsettings.gain_roll_rate = [80]\n',
            ["axes.settings.gain_roll_rate", "unknown axis"],
        ),
        ('[sweep]\nscenario = "hover"\n[axes]\n"fault.t_s" = [1]\n', ["needs axes.fault.rotor"]),
        ('[sweep]\nscenario = "hover"\n[uncertainty]\nmass = 2\n', ["uncertainty", "[0, 1)"]),
        (
            '[sweep]\nscenario = "hover"\n[uncertainty]\nwings = 0.1\n',
            ["unknown plant uncertainty"],
        ),
        ('[sweep]\nscenario = "hover"\nsamples = 0\n', ["sweep.samples"]),
        ('[sweep]\nscenario = "hover"\ncolour = 1\n', ["sweep.colour", "unknown key"]),
        ('[sweep\nscenario = "hover"\n', ["not valid TOML"]),
        ("[axes]\nseed = [1]\n", ["missing [sweep]"]),
    ],
)
def test_invalid_sweep_files_are_refused_with_one_clear_line(tmp_path, text, words):
    msg = _error(tmp_path, text)
    assert str(tmp_path / "s.toml") in msg
    for w in words:
        assert w in msg


def test_axes_change_the_scenario_as_documented():
    sc = get("dist-x")
    out = apply_axes(sc, {"disturbance.g": 1.0, "fault.rotor": 2, "fault.effectiveness": 0.5,
                          "fault.total_after_s": 2.0})  # fmt: skip
    body = [e for e in out.events if e.kind == "body_acceleration"]
    assert body[0].accel_m_s2 == pytest.approx(9.80665)
    props = [
        (e.t_s, e.propeller, e.effectiveness)
        for e in out.events
        if e.kind == "propeller_effectiveness"
    ]
    assert props == [(1.0, 2, 0.5), (3.0, 2, 0.0)]
    tr = apply_axes(get("transit-fast"), {"transit.speed_m_s": 1.5})
    assert tr.vision.transit_xy_m_s == 1.5


def test_plant_draws_are_seeded_bounded_and_leave_the_nominal_plant_alone():
    a, ca = draw_params(5)
    b, cb = draw_params(5)
    c, _ = draw_params(6)
    assert a == b and ca == cb and a != c
    for group, fields in GROUPS.items():
        for f in fields:
            nominal = getattr(HEXA_XL, f)
            assert abs(getattr(a, f) - nominal) <= 0.10 * abs(nominal) + 1e-12, (group, f)
    assert a.battery_initial_soc <= 1.0
    assert HEXA_XL.mass_kg == 2.15  # the design's plant is untouched


def test_a_plant_axis_fixes_its_group_instead_of_drawing_it(tmp_path):
    s = _spec(tmp_path, '[sweep]\nscenario = "hover"\n[axes]\n"plant.mass" = [1.1]\n')
    run = s.run(0)
    assert plant_params(run).mass_kg == pytest.approx(2.15 * 1.1)
    row = base_row(run)
    assert row["plant_mass_scale"] == 1.1 and row["plant_mass_kg"] == pytest.approx(2.365)
    assert row["plant_inertia_xx_kg_m2"] != HEXA_XL.inertia_xx_kg_m2  # still drawn


def test_grid_order_is_the_product_of_the_sorted_axes(tmp_path):
    import itertools

    s = _spec(
        tmp_path,
        '[sweep]\nscenario = "dist-x"\n[axes]\n"fault.rotor" = [1, 2, 3]\n"disturbance.g" = [0.5, 1.0]\n'
        '"fault.effectiveness" = [0.0, 0.5]\n',
    )
    names = sorted(s.axes)
    want = [
        dict(zip(names, v, strict=True)) for v in itertools.product(*(s.axes[a] for a in names))
    ]
    assert [r.params for r in s.runs()] == want


def test_trial_seconds_count_from_each_scenarios_trial_start_like_fly_seconds(tmp_path):
    from emulator.testbed.flight.scenarios import get

    s = _spec(tmp_path, '[sweep]\nscenarios = ["hover", "dist-x"]\ntrial_seconds = 4.0\n')
    assert [r.seconds for r in s.runs()] == [
        get("hover").trial_start_s + 4.0,
        get("dist-x").trial_start_s + 4.0,
    ]
    both = '[sweep]\nscenario = "hover"\nseconds = 20.0\ntrial_seconds = 4.0\n'
    assert "not both" in _error(tmp_path, both)


def test_gain_axes_become_the_eeprom_gain_settings_the_firmware_boots_from(tmp_path):
    from emulator.testbed.sweep.execute import child_env, gain_pct, settings_image
    from firmware import eeprom
    from protocol.messages import GAIN_FIELDS

    s = _spec(
        tmp_path,
        '[sweep]\nscenario = "hover"\n[axes]\n"baseline.gain_scale" = [0.5, 1.26]\n'
        "settings.gain_roll_rate_pct = [80]\n",
    )
    half, more = s.runs()
    assert [gain_pct(x) for x in (0.0, 0.5, 1.26, 1.995, 2.0)] == [0, 50, 126, 200, 200]
    image, changed = settings_image(half)
    block = eeprom.parse_block(image[1:-2])
    # every gain 50 % but the one the settings axis names (applied after the scale)
    assert {n: block[n] for n in GAIN_FIELDS} == {
        n: 80 if n == "gain_roll_rate_pct" else 50 for n in GAIN_FIELDS
    }
    assert changed == {n: block[n] for n in GAIN_FIELDS}
    assert settings_image(more)[1]["gain_alt_pos_pct"] == 126
    # a gain axis flies the firmware's own law: nothing forces the interpreted build
    assert child_env(half).get("HEXAMAC_INTERPRETED") == os.environ.get("HEXAMAC_INTERPRETED")
    row = base_row(half)
    assert row["baseline_gain_scale"] == 0.5 and row["settings_gain_roll_rate_pct"] == 80
    assert "settings_gain_alt_pos_pct" not in row  # a column only for the gains swept
    # with a thesis law in the sweep the percentages are of that law's design
    t = _spec(
        tmp_path,
        '[sweep]\nscenario = "hover"\n[axes]\nlaw = ["thesis"]\n"baseline.gain_scale" = [0.9]\n',
    )
    assert eeprom.parse_block(settings_image(t.run(0))[0][1:-2])["law"] == 1
