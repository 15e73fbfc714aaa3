"""Crash-safe output: folder locks, a killed writer's leftovers, writability checked up front, and
settings compared by name."""

import os
import subprocess
import sys
import textwrap

import pytest

from hiroc.utils.io import (
    atomic_write_bytes,
    check_writable,
    check_writable_file,
    lock_folder,
    remove_orphans,
    write_file_atomically,
)
from hiroc.utils.settings import SettingsMismatch, check_settings


@pytest.fixture
def read_only_dir(tmp_path):
    """A folder no file can be made in: chmod where that binds (not root), else a read-only
    tmpfs (root); skipped where neither can be had."""
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o555)
    try:
        (folder / "probe").touch()
    except PermissionError:
        yield folder
        folder.chmod(0o755)
        return
    (folder / "probe").unlink()
    folder.chmod(0o755)
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "ro,size=64k", "tmpfs", str(folder)],
                      capture_output=True).returncode:  # fmt: skip
        pytest.skip("no way to make a read-only folder here")
    try:
        yield folder
    finally:
        subprocess.run(["umount", str(folder)], check=True)


def test_a_second_process_is_refused_with_the_holders_pid(tmp_path):
    code = textwrap.dedent(f"""
        from hiroc.utils.io import FolderInUse, lock_folder
        try:
            with lock_folder({str(tmp_path)!r}):
                print("got it")
        except FolderInUse as e:
            print(e)
    """)
    with lock_folder(tmp_path):
        with lock_folder(tmp_path):  # the same process may take it again
            pass
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
        assert f"in use by another hiroc process (pid {os.getpid()})" in out.stdout
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.stdout.strip() == "got it"  # released


def test_a_killed_writers_temporary_files_are_removed(tmp_path):
    dead = tmp_path / ".x_demo.hdf5.tmp99999999"  # no such pid: its process is gone
    dead_folder = tmp_path / ".checkpoint.tmp99999999-tmpab12"
    dead_folder.mkdir()
    dead.write_bytes(b"half")
    mine = tmp_path / f".y.tmp{os.getpid()}-tmpcd34"  # a live writer's
    mine.write_bytes(b"in progress")
    keep = tmp_path / ".not_a_temp"
    keep.write_bytes(b"")
    with lock_folder(tmp_path):
        assert not dead.exists() and not dead_folder.exists()
    assert mine.exists() and keep.exists()
    assert remove_orphans(tmp_path) == []


def test_outputs_that_cannot_be_written_fail_before_the_work(read_only_dir, tmp_path):
    with pytest.raises(PermissionError, match="cannot write there"):
        check_writable(read_only_dir / "out")
    with pytest.raises(PermissionError, match="cannot write there"):
        check_writable_file(read_only_dir / "report.json")
    with pytest.raises(PermissionError, match="cannot write there"), lock_folder(read_only_dir):
        pass
    with pytest.raises(IsADirectoryError, match="is a folder"):
        check_writable_file(tmp_path)
    (tmp_path / "a_file").touch()
    with pytest.raises(PermissionError, match="cannot write there"):
        check_writable(tmp_path / "a_file" / "below")


def test_commands_refuse_an_output_they_cannot_write_before_any_work(read_only_dir, capsys):
    from hiroc.cli import main

    for argv in (
        ["data", "generate", "--suite", "object", "--task", "1", "--out", str(read_only_dir)],
        ["expert", "--suite", "object", "--task", "1", "--json", str(read_only_dir / "x.json")],
        ["eval", "planner", "--data", str(read_only_dir), "--out", str(read_only_dir / "cv.json")],
        ["render", "--suite", "object", "--out", str(read_only_dir / "sheet.png")],
    ):
        assert main(argv) == 2, argv
        assert "cannot write there" in capsys.readouterr().err, argv


def test_atomic_write_leaves_no_temporary_behind(tmp_path):
    atomic_write_bytes(tmp_path / "a.json", b"{}")
    assert [p.name for p in tmp_path.iterdir()] == ["a.json"]


def test_a_failed_write_keeps_the_previous_file_and_no_temporary(tmp_path):
    path = tmp_path / "demo.hdf5"
    path.write_bytes(b"previous")

    def half_then_fail(tmp):
        tmp.write_bytes(b"half")
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        write_file_atomically(path, half_then_fail)
    assert [p.name for p in tmp_path.iterdir()] == ["demo.hdf5"]
    assert path.read_bytes() == b"previous"
    write_file_atomically(path, lambda tmp: tmp.write_bytes(b"new"))
    assert path.read_bytes() == b"new" and len(list(tmp_path.iterdir())) == 1


def test_settings_mismatch_names_the_setting_and_both_values():
    recorded = {"config": {"steps": 300, "model": {"d_model": 32}}, "conditioning": "subgoal"}
    wanted = {"config": {"steps": 300, "model": {"d_model": 64}}, "conditioning": "instruction"}
    with pytest.raises(SettingsMismatch) as e:
        check_settings(recorded, wanted, "runs/e/checkpoint", "train into another folder")
    message = str(e.value)
    assert "runs/e/checkpoint was made with other settings" in message
    assert 'conditioning: "subgoal" there, "instruction" now' in message
    assert "config.model.d_model: 32 there, 64 now" in message
    check_settings(recorded, recorded, "x", "y")  # equal: nothing raised
    check_settings({"a": (1, 2)}, {"a": [1, 2]}, "x", "y")  # as JSON records them
