"""Both console programs answer --help and --version, directly and via python -m."""

from __future__ import annotations

import subprocess
import sys

import pytest

from emulator.testbed.cli import main as fcemu_main
from ground_station.cli import main as fcgs_main


@pytest.mark.parametrize("main,prog", [(fcemu_main, "fcemu"), (fcgs_main, "fcgs")])
def test_version_prints_program_and_version(main, prog, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith(prog + " ")


@pytest.mark.parametrize("module", ["emulator", "ground_station"])
def test_python_dash_m_shows_help(module):
    res = subprocess.run([sys.executable, "-m", module, "--help"], capture_output=True, text=True)
    assert res.returncode == 0
    assert "usage:" in res.stdout


@pytest.mark.parametrize("main", [fcemu_main, fcgs_main])
def test_every_listed_subcommand_has_help(main, capsys):
    from protocol.cli_support import discover

    package = "emulator.testbed.commands" if main is fcemu_main else "ground_station.commands"
    for mod in discover(package):
        with pytest.raises(SystemExit) as exc:
            main([mod.NAME, "--help"])
        assert exc.value.code == 0
        assert "usage:" in capsys.readouterr().out
