"""Paths of an untrusted dataset stay inside it (bpy-free; every command that reads a dataset calls this).

The rule, the same in every command:

- A name read from a dataset or a manifest (a split in a generator's manifest, ...) is a plain relative
  path: not absolute, no ``..`` component, no NUL byte; joined to its root it must resolve inside the root.
- A symlink under a dataset whose target (followed through every link) lies inside the dataset is read as
  its target: the commands see the file or folder it points to, and ``merge`` writes the target's content
  (a hard link or a copy of it), never a link. A dangling one inside is a missing file.
- A symlink whose target leaves the dataset, a symlink loop, and anything that is neither a regular file nor
  a folder (a FIFO, a device, a socket) are refused by name, before the command reads or writes anything
  under the dataset: :class:`UnsafePathError`, a UserError (exit 2).
- The dataset root itself may be a symlink (the user named it): it is resolved first.

The check reads directory listings only (the links' targets, no file content). It does not guard against a
dataset that changes while a command runs (a race needs a local attacker, not a pull request).
"""

from __future__ import annotations

import os
import stat
from collections.abc import Iterable, Iterator
from pathlib import Path

from common.errors import UserError


class UnsafePathError(UserError):
    """A path of a dataset that leaves it (or is not a plain file or folder); the message names it."""


def _real(p: Path) -> Path:
    """``p`` with every symlink followed; a loop (or a chain too long to follow) is an UnsafePathError."""
    try:
        r = Path(os.path.realpath(p, strict=False))
    except (OSError, RuntimeError, ValueError) as e:
        raise UnsafePathError(f"{show(p)}: cannot be resolved ({e})") from None
    if os.path.islink(r):  # realpath gives up on a loop and returns a path that is still a link
        raise UnsafePathError(f"{show(p)}: a symlink loop; refused")
    return r


def show(p) -> str:
    """A path for a message: as it is, or quoted with escapes when it holds a control character (a name
    from the dataset must not start a new line in a log: a CI workflow command)."""
    s = str(p)
    return s if s.isprintable() else repr(s)


def _within(p: Path, root: Path) -> bool:
    return p == root or root in p.parents


def real_root(root: Path) -> Path:
    """The dataset folder, resolved (a root given as a symlink is the user's choice, not the dataset's)."""
    return _real(Path(root))


def inside(root: Path, p: Path, what: str = "") -> Path:
    """``p`` (a path under ``root``), refused unless it resolves inside ``root``; returns ``p`` unchanged."""
    r = _real(Path(p))
    rr = real_root(root)
    if not _within(r, rr):
        link = _first_link(Path(p), Path(root))
        via = f"a symlink to {show(os.readlink(link))}" if link is not None else f"resolves to {show(r)}"
        name = link if link is not None else p
        raise UnsafePathError(
            f"{show(name)}{' (' + what + ')' if what else ''}: {via}, outside the dataset {root}; "
            "refused (symlinks must stay inside the dataset)"
        )
    return Path(p)


def _first_link(p: Path, root: Path) -> Path | None:
    """The first component of ``p`` below ``root`` that is a symlink (for the message), or None."""
    try:
        rel = p.relative_to(root)
    except ValueError:
        return None
    cur = root
    for part in rel.parts:
        cur = cur / part
        if cur.is_symlink():
            return cur
    return None


def plain_name(value, where: str) -> str:
    """A single folder name read from a file (a split): no separator, not ``.`` or ``..``, no NUL."""
    if not (
        isinstance(value, str)
        and value
        and value not in (".", "..")
        and "/" not in value
        and "\\" not in value
        and "\0" not in value
    ):
        raise UnsafePathError(
            f"{where}: must be a plain folder name (no '/', not '.' or '..'), got {value!r}"
        )
    return value


def safe_join(root: Path, rel, where: str) -> Path:
    """``root / rel`` for a relative path ``rel`` read from a file (``where`` names the file and key): refused
    when ``rel`` is absolute, has a ``..`` component or a NUL, or resolves outside ``root``."""
    if not isinstance(rel, str) or not rel or "\0" in rel:
        raise UnsafePathError(f"{where}: must be a relative path inside the dataset, got {rel!r}")
    pr = Path(rel)
    if pr.is_absolute() or rel.startswith(("/", "\\")) or ".." in pr.parts or ".." in rel.split("\\"):
        raise UnsafePathError(
            f"{where}: must be a relative path inside the dataset (not absolute, no '..'), got {rel!r}"
        )
    return inside(root, Path(root) / pr, where)


def _kind(mode: int) -> str:
    for test, name in (
        (stat.S_ISFIFO, "a FIFO"),
        (stat.S_ISSOCK, "a socket"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
    ):
        if test(mode):
            return name
    return "not a regular file or folder"


def check_tree(root: Path, parts: Iterable[str] = ()) -> Path:
    """Refuse a dataset with a path that leaves it, before anything is read: the root's own entries, and every
    entry below the folders ``parts`` (e.g. ``models``, a split) and below the in-dataset targets of folder
    symlinks found there (each folder once). Returns the resolved root."""
    root = Path(root)
    rr = real_root(root)
    for n in _listdir(root):
        _check_entry(root / n, root, rr)
    todo: list[tuple[Path, Path | None]] = [(root / p, None) for p in parts if os.path.lexists(root / p)]
    seen: set[Path] = set()
    while todo:
        d, real = todo.pop()
        if real is None:  # a part, or a symlink / special entry found below: checked (and resolved) here
            is_dir, real = _check_entry(d, root, rr)
            if not is_dir:
                continue
        assert real is not None  # a folder: _check_entry gave its resolved path
        if real in seen:
            continue
        seen.add(real)
        try:
            with os.scandir(d) as it:
                found = list(it)
        except OSError as e:
            raise UserError(f"{d}: cannot list the folder ({e.strerror})") from None
        for ent in found:  # the file type from the listing: no stat call for plain files and folders
            if ent.is_file(follow_symlinks=False):
                continue
            todo.append((d / ent.name, real / ent.name if ent.is_dir(follow_symlinks=False) else None))
    return rr


def check_dataset(root: Path, split: str, models: str = "models") -> Path:
    """:func:`check_tree` over what the BOP tools read: the root's files, the models folders and the split."""
    return check_tree(root, (models, "models_eval", split))


def _listdir(d: Path) -> list[str]:
    try:
        return sorted(os.listdir(d))
    except OSError as e:
        raise UserError(f"{d}: cannot list the folder ({e.strerror})") from None


def _check_entry(p: Path, root: Path, rr: Path) -> tuple[bool, Path | None]:
    """(is a folder, its resolved path) for an entry that is allowed; raises for one that is not."""
    try:
        st = os.lstat(p)
    except OSError as e:
        raise UserError(f"{p}: cannot be read ({e.strerror})") from None
    if stat.S_ISLNK(st.st_mode):
        r = _real(p)
        if not _within(r, rr):
            raise UnsafePathError(
                f"{show(p)}: a symlink to {show(os.readlink(p))}, outside the dataset {root}; refused "
                "(symlinks must stay inside the dataset)"
            )
        try:
            st = os.stat(p)
        except OSError:  # dangling inside the dataset: a missing file, reported where it is read
            return False, None
        p = r
    if stat.S_ISDIR(st.st_mode):
        return True, _real(p)
    if not stat.S_ISREG(st.st_mode):
        raise UnsafePathError(f"{show(p)}: {_kind(st.st_mode)}, not a file; refused in a dataset")
    return False, None


def walk_files(d: Path, root: Path) -> Iterator[tuple[Path, Path]]:
    """(path, path relative to ``d``) of every file under ``d``, sorted, following the folder symlinks that
    stay inside ``root`` (each folder once: no loop), refusing the others (see :func:`check_tree`)."""
    d, root = Path(d), Path(root)
    rr = real_root(root)
    seen: set[Path] = set()

    def rec(cur: Path, rel: Path):
        is_dir, real = _check_entry(cur, root, rr)
        if not is_dir or real in seen:
            return
        assert real is not None  # a folder: _check_entry gave its resolved path
        seen.add(real)
        for n in _listdir(cur):
            p = cur / n
            sub_dir, _ = _check_entry(p, root, rr)
            if sub_dir:
                yield from rec(p, rel / n)
            elif p.is_file():
                yield p, rel / n

    if d.is_dir():
        yield from rec(d, Path())
