"""Crash-safe output: a file or folder appears under its final name only once it is complete and
on disk (written, fsynced, renamed), a kill at any instant leaves a complete previous version, and
a folder one process writes into is locked against a second writer.

Temporary names are `.<name>.tmp<pid>-<suffix>`: whatever a killed process left under such a name
is removed by the next writer of that folder (`remove_orphans`, run when a lock is taken).

A folder written by `write_folder_atomically` (a checkpoint) is a generation: `.<name>.<N>`,
renamed into place only once complete and fsynced, with `<name>` a symlink to the newest. The
newest generation is the truth (`resolve_folder`); the symlink, switched atomically after the
rename, lets plain paths such as `RUN/checkpoint/trainer.json` keep working.
"""

from __future__ import annotations

import contextlib
import fcntl
import io
import json
import os
import re
import secrets
import shutil
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np


def _umask() -> int:
    # Linux reports it without changing it (os.umask can only read by setting, which races
    # with threads creating files)
    try:
        with open("/proc/self/status") as f:
            return next(int(line.split()[1], 8) for line in f if line.startswith("Umask:"))
    except (OSError, StopIteration, ValueError):
        mask = os.umask(0o022)
        os.umask(mask)
        return mask


# mkstemp creates files 0600; the result gets the mode a plain open() would have given it
_FILE_MODE = 0o666 & ~_umask()
_TEMP = re.compile(r"^\..+\.tmp(\d+)(-.*)?$")


class FolderInUse(OSError):
    """Another live process holds the folder's lock; the message names its pid."""


def temp_path(final: str | os.PathLike, kind: str = "tmp") -> Path:
    """A fresh temporary name beside `final` (this process's pid and a random part) that
    `remove_orphans` recognises once the process is gone (`kind`: tmp, link or trash)."""
    final = Path(final)
    return final.parent / f".{final.name}.tmp{os.getpid()}-{kind}{secrets.token_hex(4)}"


def fsync_dir(path: str | os.PathLike) -> None:
    """Makes the entries of folder `path` (a rename into it) durable."""
    fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_tree(root: Path) -> None:
    for folder, _, files in os.walk(root):
        for name in files:
            fd = os.open(os.path.join(folder, name), os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
        fsync_dir(folder)


def _remove(path: Path) -> None:
    """Removes a file or folder; a folder is first renamed to a temporary name, so that a kill
    in the middle of the deletion leaves nothing that looks complete."""
    if path.is_symlink() or not path.is_dir():
        path.unlink(missing_ok=True)
        return
    trash = temp_path(path, "trash")
    path.rename(trash)
    shutil.rmtree(trash, ignore_errors=True)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process
        return True
    return True


def remove_orphans(folder: str | os.PathLike) -> list[str]:
    """Removes the temporary files and folders in `folder` whose process is gone (a killed
    write); returns their names."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    removed = []
    for entry in folder.iterdir():
        m = _TEMP.match(entry.name)
        if m and int(m.group(1)) != os.getpid() and not _alive(int(m.group(1))):
            if entry.is_dir() and not entry.is_symlink():
                shutil.rmtree(entry, ignore_errors=True)
            else:
                entry.unlink(missing_ok=True)
            removed.append(entry.name)
    return removed


# ---- files ---------------------------------------------------------------------------------------
def write_file_atomically(path: str | os.PathLike, write: Callable[[Path], None]) -> Path:
    """`write(tmp)` creates a temporary file beside `path`; once complete it is fsynced and
    renamed over `path`, and the folder is fsynced. If `write` raises, the temporary goes."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temp_path(path)
    try:
        write(tmp)
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    fsync_dir(path.parent)
    return path


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """`data` into a temporary file beside `path`, then `write_file_atomically`'s rename."""

    def write(tmp: Path) -> None:
        with open(tmp, "xb") as f:
            os.fchmod(f.fileno(), _FILE_MODE)
            f.write(data)

    return write_file_atomically(path, write)


def atomic_write_json(path: str | os.PathLike, obj: Any) -> Path:
    return atomic_write_bytes(path, (json.dumps(obj, indent=2) + "\n").encode())


def read_json(path: str | os.PathLike) -> Any:
    """Read JSON, naming the file in any error."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file")
    try:
        return json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ValueError(f"{path}: not valid JSON ({e})") from e


def atomic_write_npz(path: str | os.PathLike, **arrays: Any) -> Path:
    """np.savez_compressed into memory, then `atomic_write_bytes`: no half-written archive."""
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return atomic_write_bytes(path, buf.getvalue())


# ---- folders in generations ----------------------------------------------------------------------
def _generations(final: Path) -> dict[int, Path]:
    pattern = re.compile(rf"^\.{re.escape(final.name)}\.(\d+)$")
    if not final.parent.is_dir():
        return {}
    return {
        int(m.group(1)): entry
        for entry in final.parent.iterdir()
        if (m := pattern.match(entry.name)) and entry.is_dir() and not entry.is_symlink()
    }


def _legacy_old(final: Path) -> list[Path]:
    # the previous protocol renamed `final` to `.<name>.old<pid>` before moving the new one in
    pattern = re.compile(rf"^\.{re.escape(final.name)}\.old\d+$")
    return sorted(e for e in final.parent.iterdir() if pattern.match(e.name) and e.is_dir())


def resolve_folder(path: str | os.PathLike) -> Path | None:
    """The newest complete version of a folder `write_folder_atomically` writes: its newest
    generation, else a plain folder at `path` (written by hand or by an older hiroc), else the
    previous version an older hiroc's interrupted swap left; None if there is none. Reads only."""
    final = Path(path)
    gens = _generations(final)
    if gens:
        return gens[max(gens)]
    if final.is_dir() and not final.is_symlink():
        return final
    if final.parent.is_dir() and (old := _legacy_old(final)):
        return old[-1]
    return None


def _point(final: Path, target: Path) -> None:
    """Switches the symlink `final` to `target` (a sibling) in one rename."""
    if final.is_symlink() and os.readlink(final) == target.name:
        return
    if final.is_dir() and not final.is_symlink():
        raise ValueError(
            f"{final} is a folder, and {target.name} beside it a newer one: remove one"
        )
    link = temp_path(final, "link")
    os.symlink(target.name, link)
    os.replace(link, final)
    fsync_dir(final.parent)


def recover_folder(path: str | os.PathLike) -> Path | None:
    """What a writer does before it writes `path` again: the newest complete version (see
    `resolve_folder`) becomes the newest generation with `path` pointing at it, and every
    other version and temporary a killed write left is removed. Returns that generation."""
    final = Path(path)
    if not final.parent.is_dir():
        return None
    remove_orphans(final.parent)
    newest = resolve_folder(final)
    if newest is not None and not _generations(final):
        # a plain folder or an older hiroc's leftover becomes generation 0
        gen0 = final.parent / f".{final.name}.0"
        newest.rename(gen0)
        fsync_dir(final.parent)
        newest = gen0
    for old in _legacy_old(final):
        _remove(old)
    if newest is None:
        if final.is_symlink():  # points at nothing
            final.unlink()
        return None
    _point(final, newest)
    for gen in _generations(final).values():
        if gen != newest:
            _remove(gen)
    return newest


def write_folder_atomically(path: str | os.PathLike, write: Callable[[Path], None]) -> Path:
    """`write(tmp)` fills a temporary folder beside `path`; once complete and fsynced it is
    renamed to the next generation (the commit point) and `path` is pointed at it, then the
    previous generation is removed. A kill at any instant leaves a complete version on disk
    that `resolve_folder` finds and `recover_folder` puts back in place. Returns `path`."""
    final = Path(path)
    final.parent.mkdir(parents=True, exist_ok=True)
    previous = recover_folder(final)
    tmp = temp_path(final)
    tmp.mkdir()
    try:
        write(tmp)
        _fsync_tree(tmp)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    gens = _generations(final)
    target = final.parent / f".{final.name}.{max(gens) + 1 if gens else 1}"
    tmp.rename(target)
    fsync_dir(final.parent)
    _point(final, target)
    if previous is not None:
        _remove(previous)
    return final


# ---- locks and writability -----------------------------------------------------------------------
_held: set[str] = set()  # the folders (resolved) this process holds: it may take them again


def check_writable(folder: str | os.PathLike) -> Path:
    """Creates `folder` if needed and proves a file can be made in it, so that a command fails
    before its work, not after; raises PermissionError naming the folder."""
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as e:
        raise PermissionError(f"{folder}: cannot write there ({e.strerror or e})") from e
    return folder


def check_writable_file(path: str | os.PathLike) -> Path:
    """`check_writable` for the folder a single output file goes to."""
    path = Path(path)
    if path.is_dir():
        raise IsADirectoryError(f"{path}: is a folder, not a file name")
    check_writable(path.parent)
    return path


@contextlib.contextmanager
def lock_folder(folder: str | os.PathLike) -> Iterator[Path]:
    """Holds `folder`'s lock (`.lock`, an flock the kernel drops when the process dies) while the
    block runs: a second process is refused with FolderInUse naming the holder's pid. Taking it
    also checks the folder is writable and removes what killed writers left (`remove_orphans`)."""
    folder = check_writable(folder)
    key = str(folder.resolve())
    if key in _held:
        yield folder
        return
    fd = os.open(folder / ".lock", os.O_RDWR | os.O_CREAT, _FILE_MODE)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
        os.close(fd)
        raise FolderInUse(
            f"{folder} is in use by another hiroc process (pid {holder}); wait for it to end "
            "or choose another output folder"
        ) from None
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        remove_orphans(folder)
        _held.add(key)
        yield folder
    finally:
        _held.discard(key)
        os.close(fd)  # drops the flock; the file stays (unlinking it would race a new taker)
