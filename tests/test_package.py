"""The installed package: version, CLI entry points, thread control."""

import json
import subprocess
import sys

import pytest

import hiroc
from hiroc.cli import main


def test_version_is_the_installed_metadata():
    from importlib.metadata import version

    assert hiroc.__version__ == version("hiroc")


def test_cli_help_lists_commands(capsys):
    assert main([]) == 0
    out = capsys.readouterr().out
    assert "usage: hiroc" in out and "info" in out


def test_hiroc_script_and_module_entry_points():
    for cmd in (["hiroc", "--version"], [sys.executable, "-m", "hiroc", "--version"]):
        res = subprocess.run(cmd, capture_output=True, text=True, check=True)
        assert res.stdout.strip() == f"hiroc {hiroc.__version__}"


def test_info_json(capsys):
    assert main(["info", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["hiroc"] == hiroc.__version__
    assert info["core_threads"] >= 1


def test_unknown_command_exits_with_usage_error(capsys):
    with pytest.raises(SystemExit) as e:
        main(["no-such-command"])
    assert e.value.code == 2
    assert "invalid choice" in capsys.readouterr().err


def test_set_num_threads_round_trip():
    n = hiroc.get_num_threads()
    try:
        hiroc.set_num_threads(1)
        assert hiroc.get_num_threads() == 1
        hiroc.set_num_threads(3)
        assert hiroc.get_num_threads() == 3
    finally:
        hiroc.set_num_threads(n)
