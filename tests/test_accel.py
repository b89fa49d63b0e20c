"""The compiled (mypyc) build is used only when it matches the sources, and changes no byte.

``accel`` serves compiled modules only from a build whose manifest hashes match
the current sources, all or nothing; the flight flown compiled and interpreted
must give the same serial capture, law trace and trajectory.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import accel
from tests.test_firmware_imports import OURS, imported_packages

REQUIRE_BUILD = bool(os.environ.get("CI"))
"""In CI the build is part of the setup (scripts/setup.sh): a missing build is a failure."""


def _fresh() -> bool:
    table, _ = accel.check_build(accel.read_manifest())
    return bool(table)


needs_build = pytest.mark.skipif(
    not _fresh() and not REQUIRE_BUILD,
    reason="no up-to-date compiled build (python3 -m accel build)",
)


def _manifest(tmp_path: Path, sha: str | None, make_so: bool = True) -> dict[str, object]:
    module = accel.COMPILED[0]
    so = tmp_path / "lib" / ("m" + accel.ext_suffix())
    if make_so:
        so.parent.mkdir(parents=True, exist_ok=True)
        so.write_bytes(b"")
    return {
        "format": accel.MANIFEST_FORMAT,
        "ext_suffix": accel.ext_suffix(),
        "modules": {
            module: {
                "extension": str(so.relative_to(tmp_path)),
                "source": str(accel.source_path(module).relative_to(accel.ROOT)),
                "sha256": sha,
            }
        },
    }


def test_build_matching_the_sources_is_accepted(tmp_path: Path):
    sha = accel.sha256_file(accel.source_path(accel.COMPILED[0]))
    table, reason = accel.check_build(_manifest(tmp_path, sha), tmp_path)
    assert list(table) == [accel.COMPILED[0]], reason


def test_build_of_an_edited_source_is_refused_as_stale(tmp_path: Path):
    table, reason = accel.check_build(_manifest(tmp_path, "0" * 64), tmp_path)
    assert table == {}
    assert "stale" in reason and accel.COMPILED[0].split(".")[-1] in reason


def test_build_missing_an_extension_is_refused(tmp_path: Path):
    sha = accel.sha256_file(accel.source_path(accel.COMPILED[0]))
    table, reason = accel.check_build(_manifest(tmp_path, sha, make_so=False), tmp_path)
    assert table == {} and "incomplete" in reason


def test_build_for_another_interpreter_or_format_is_refused(tmp_path: Path):
    sha = accel.sha256_file(accel.source_path(accel.COMPILED[0]))
    m = _manifest(tmp_path, sha)
    assert accel.check_build({**m, "ext_suffix": ".cpython-299-x.so"}, tmp_path)[0] == {}
    assert accel.check_build({**m, "format": 99}, tmp_path)[0] == {}
    same_suffix_other_python = {**m, "python": "3.11.0a0"}
    table, reason = accel.check_build(same_suffix_other_python, tmp_path)
    assert table == {} and "3.11.0a0" in reason
    assert accel.check_build({**m, "python": sys.version.split()[0]}, tmp_path)[0] != {}
    assert accel.check_build(None, tmp_path) == ({}, accel.check_build(None)[1])
    assert "no compiled build" in accel.check_build(None)[1]


def test_accel_itself_imports_none_of_our_packages():
    src = (accel.ROOT / "accel" / "__init__.py").read_text()
    assert imported_packages(src) & OURS == set()


def _py(code: str, **env: str) -> str:
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        cwd=accel.ROOT,
        env={**os.environ, **env},
        check=True,
    )
    return out.stdout.strip()


def test_environment_variable_forces_the_interpreted_sources():
    code = "import emulator.chip.mcu as m, accel; print(accel.status().mode, m.__file__)"
    mode, path = _py(code, HEXAMAC_INTERPRETED="1").split()
    assert mode == "interpreted" and path.endswith("mcu.py")


@needs_build
def test_fresh_build_serves_every_compiled_module_and_the_plant_specialisations():
    code = (
        "import json, accel, importlib, plant.dynamics as d\n"
        "mods = {n: importlib.import_module(n).__file__ for n in accel.COMPILED}\n"
        "print(json.dumps([accel.status().mode, mods, type(d.RK4_STEP).__name__,"
        " d.RK4_STEP.__module__]))"
    )
    mode, mods, kind, rk4_module = json.loads(_py(code, HEXAMAC_INTERPRETED=""))
    assert mode == "compiled"
    assert all(str(accel.BUILD_DIR) in f and f.endswith(accel.ext_suffix()) for f in mods.values())
    assert kind == "builtin_function_or_method" and rk4_module.startswith("hexamac_gen_")


@needs_build
def test_module_imported_from_source_before_enabling_keeps_everything_interpreted():
    code = (
        "import sys, types, accel\n"
        "sys.modules['emulator.chip.mcu'] = types.ModuleType('emulator.chip.mcu')\n"
        "print(accel.enable())"
    )
    out = _py(code, HEXAMAC_INTERPRETED="")
    assert out.startswith("interpreted") and "emulator.chip.mcu" in out


def test_plant_module_name_follows_its_text():
    import dataclasses

    from plant import dynamics
    from plant.params import HEXA_XL

    a = dynamics.derivative_module_source(HEXA_XL)
    quiet = dataclasses.replace(HEXA_XL, gyro_noise_deg_s_rms=0.0)
    soft = dataclasses.replace(HEXA_XL, ground_stiffness_n_per_m=1000.0)
    assert dynamics.derivative_module_source(quiet) == a  # noise is not in the derivative
    assert dynamics.specialised_module_name(dynamics.derivative_module_source(soft)) != (
        dynamics.specialised_module_name(a)
    )


def _fly(out: Path, interpreted: bool) -> dict[str, object]:
    env = {**os.environ, "HEXAMAC_INTERPRETED": "1" if interpreted else ""}
    subprocess.run(
        [sys.executable, "-m", "emulator", "fly", "--scenario", "hover", "--seconds", "8"]
        + ["--quiet", "--out", str(out)],
        cwd=accel.ROOT,
        env=env,
        check=True,
        capture_output=True,
    )
    return json.loads((out / "summary.json").read_text())


@pytest.mark.slow
@needs_build
def test_compiled_and_interpreted_flights_give_identical_bytes(tmp_path: Path):
    s_c = _fly(tmp_path / "compiled", interpreted=False)
    s_i = _fly(tmp_path / "interpreted", interpreted=True)
    assert (s_c["build"], s_i["build"]) == ("compiled", "interpreted")
    for name in ("serial_tx.hxraw", "law_trace.npz", "trajectory.npz"):
        a = (tmp_path / "compiled" / name).read_bytes()
        b = (tmp_path / "interpreted" / name).read_bytes()
        assert a == b, f"{name} differs between the compiled and the interpreted build"
    assert s_c["serial_tx_bytes"] == s_i["serial_tx_bytes"] > 0
