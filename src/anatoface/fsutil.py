"""Atomic file and folder output: never leave a half-written result behind.

Every writer of anatoface goes through these helpers: a temporary file (or folder) beside
the target, renamed onto it with :func:`os.replace` once complete. Temporary files get the
permissions an ordinary ``open`` would give (``0o666`` less the umask), not ``mkstemp``'s ``0o600``.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import re
import shutil
import tempfile
import time
import zipfile
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import IO

from .errors import InputError

log = logging.getLogger(__name__)


def _umask_mode(base: int = 0o666) -> int:
    mask = os.umask(0)
    os.umask(mask)
    return base & ~mask


def os_reason(exc: OSError) -> str:
    """Why an ``OSError`` happened, on one line (``strerror``, else the message; no file name).

    Examples
    --------
    >>> os_reason(OSError(28, "No space left on device", "/x/model.npz"))
    'No space left on device'
    >>> os_reason(ConnectionRefusedError("Connect call failed\\n  ('10.0.0.1', 8786)"))
    "Connect call failed ('10.0.0.1', 8786)"
    """
    return " ".join(str(exc.strerror or exc or type(exc).__name__).split())


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` on success.

    On an exception the temporary file is removed and ``path`` is untouched.
    The temporary name keeps the suffix so format-sniffing writers still work.
    The parent folder is created when missing. (:func:`atomic_files` for one target.)
    """
    with atomic_files([path]) as (tmp,):
        yield tmp


@contextlib.contextmanager
def atomic_open(path: str | Path, mode: str = "wb", **kwargs) -> Iterator[IO]:
    """Open a temporary file beside ``path``; on success it replaces ``path``.

    Parameters
    ----------
    path : str or Path
        Final destination. Its folder must exist.
    mode : {'wb', 'w'}
        Binary or text mode; ``kwargs`` go to :func:`open` (e.g. ``encoding``).

    Raises
    ------
    InputError
        The destination folder does not exist or is not writable.
    """
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise InputError(f"cannot write {path}: folder {folder} does not exist")
    if path.is_dir():
        raise InputError(f"cannot write {path}: it is a folder")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=folder)
    except OSError as exc:
        raise InputError(f"cannot write {path}: {os_reason(exc)}") from None
    _ACTIVE.add(Path(tmp))
    try:
        with os.fdopen(fd, mode, **kwargs) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, _umask_mode())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    finally:
        _ACTIVE.discard(Path(tmp))


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_open(path, "wb") as fh:
        fh.write(data)


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write UTF-8 ``text`` to ``path`` atomically."""
    with atomic_open(path, "w", encoding="utf-8", newline="\n") as fh:
        fh.write(text)


#: what an existing folder must hold to be recognised as an earlier output of each kind (and so be
#: replaceable by a new one); any other non-empty folder is refused instead of being deleted
OUTPUT_KINDS: dict[str, tuple[str, ...]] = {
    "model": ("model.npz",),
    "database": ("database.json", "labels.csv"),
    "prototype": ("skin.ply", "skull.ply", "muscles.json", "landmarks.json"),
    "layers": ("landmarks.json",),
}
#: every entry anatoface itself puts in a folder of each kind (``animate`` adds expressions.npz to
#: a model folder); a folder with anything else is refused, so no user file is ever deleted
OUTPUT_ENTRIES: dict[str, frozenset[str]] = {
    "model": frozenset({"model.npz", "skin.ply", "report.json", "preview.png", "anatomy.png", "view.html",
                        "expressions.npz"}),
    "database": frozenset({"database.json", "labels.csv"}),  # plus one folder per subject it names
    "prototype": frozenset({"skin.ply", "skull.ply", "muscles.json", "landmarks.json", "landmarks.mrk.json",
                            "ict_index.npy", "tissue_depth.json", "prototype.png"}),
    "layers": frozenset({f"{layer}{ext}" for layer in ("skin", "skull") for ext in (".ply", ".obj", ".vtk")}
                        | {"muscles.json", "landmarks.json", "landmarks.mrk.json", "head.glb", "skin.mtl", "ibug68.pts", "ibug68.json",
                           "skin.png", "skin.jpg"}),
}
#: name endings of the further files a folder of each kind may hold (``export`` names its point
#: lists after the model: ``<name>.mrk.json``, ``<name>.fcsv``, ``<name>.pp``)
OUTPUT_SUFFIXES: dict[str, tuple[str, ...]] = {"layers": (".mrk.json", ".fcsv", ".pp")}

#: temporary files and folders being written now (removed by :func:`remove_temporaries`)
_ACTIVE: set[Path] = set()


def remove_temporaries() -> None:
    """Remove the temporary outputs still being written (for a signal handler that exits at once)."""
    for tmp in list(_ACTIVE):
        with contextlib.suppress(OSError):
            if tmp.is_dir():
                shutil.rmtree(tmp, ignore_errors=True)
            else:
                tmp.unlink()
        _ACTIVE.discard(tmp)


def stale_temporaries(path: str | Path, *, min_age_s: float = 600.0) -> list[Path]:
    """The temporary siblings of ``path`` that a killed run of :func:`atomic_dir` left behind.

    They are recognised by their name (``.NAME-XXXXXXXX`` and ``.NAME-old-XXXXXXXX``, as
    :func:`tempfile.mkdtemp` makes them) and by holding only what an anatoface output holds;
    a folder touched less than ``min_age_s`` seconds ago may be another run's, still writing,
    and is left (a batch, which holds its output's lock, passes 0).

    Examples
    --------
    >>> import tempfile
    >>> d = Path(tempfile.mkdtemp())
    >>> (d / ".face-abc123_z").mkdir(); _ = (d / ".face-abc123_z" / "skin.ply").write_text("x")
    >>> (d / ".face-notmine").mkdir()
    >>> [p.name for p in stale_temporaries(d / "face", min_age_s=0)]
    ['.face-abc123_z']
    """
    path = Path(path)
    pat = re.compile(rf"^\.{re.escape(path.name)}-(?:old-)?[a-z0-9_]{{8}}$")
    known = set().union(*OUTPUT_ENTRIES.values()) | {"x"}  # "x": the earlier output renamed aside
    out = []
    now = time.time()
    try:
        entries = list(path.parent.iterdir()) if path.parent.is_dir() else []
    except OSError:
        return []
    for e in entries:
        if not pat.match(e.name) or e in _ACTIVE:
            continue
        try:
            if not e.is_dir() or e.is_symlink() or now - e.stat().st_mtime < min_age_s:
                continue
            if all(c.name in known or c.name.startswith(".") for c in e.iterdir()):
                out.append(e)
        except OSError:
            continue
    return sorted(out)


def remove_stale_temporaries(path: str | Path, *, min_age_s: float = 600.0) -> list[Path]:
    """Remove :func:`stale_temporaries` of ``path``; return what was removed."""
    gone = []
    for e in stale_temporaries(path, min_age_s=min_age_s):
        shutil.rmtree(e, ignore_errors=True)
        if not e.exists():
            gone.append(e)
    if gone:
        log.info("removed %d temporary folder(s) a killed run left beside %s", len(gone), path)
    return gone


def resolve(path: str | Path) -> Path:
    """``Path(path).resolve()``, with a symlink loop or an unreadable path as an :class:`InputError`."""
    try:
        return Path(path).resolve()
    except (RuntimeError, OSError) as exc:  # RuntimeError: "Symlink loop from ..."
        raise InputError(f"cannot use the path {path}: {exc}") from None


def _foreign_entries(folder: Path, kind: str) -> list[str]:
    """Names in ``folder`` that an output of ``kind`` does not write there."""
    files, dirs = OUTPUT_ENTRIES[kind], set()
    if kind == "database":  # one folder per subject that its database.json names

        with contextlib.suppress(OSError, ValueError, AttributeError):
            dirs = {x for x in json.loads((folder / "database.json").read_text()).get("subjects", [])
                    if isinstance(x, str)}
    ends = OUTPUT_SUFFIXES.get(kind, ())
    return sorted(e.name for e in folder.iterdir() if e.name not in (dirs if e.is_dir() else files)
                  and not (e.is_file() and e.name.endswith(ends)))


#: the member of a model bundle's ``.npz`` archive that marks it as one (:func:`anatoface.model.is_bundle`)
BUNDLE_MARKER = "format.npy"


def zip_has_member(path: str | Path, name: str) -> bool:
    """Whether ``path`` is a zip archive (an ``.npz``) with a member ``name``, without reading it."""
    try:
        with zipfile.ZipFile(path) as z:
            return name in z.namelist()
    except (OSError, zipfile.BadZipFile):
        return False


def check_output_dir(path: str | Path, *, kind: str, inputs: Iterable[str | Path] = ()) -> Path:
    """Refuse an output folder that a new output of ``kind`` must not replace.

    A folder is replaced as a whole, so an existing one may only be an earlier output of the
    same kind (it holds the files :data:`OUTPUT_KINDS` lists) or empty. Called before the work
    starts (so a mistake costs no time) and again by :func:`atomic_dir`.

    Parameters
    ----------
    path : str or Path
        Output folder.
    kind : {'model', 'database', 'prototype', 'layers'}
    inputs : iterable of paths
        The command's input files or folders; the output folder may not hold any of them.

    Returns
    -------
    Path
        ``path``, resolved.

    Raises
    ------
    InputError
        ``path`` is a file, the current folder or one above it, holds an input, is a
        non-empty folder that is not an earlier output of this kind, or holds files or
        folders besides those such an output has (:data:`OUTPUT_ENTRIES`).
    """
    if kind not in OUTPUT_KINDS:
        raise ValueError(f"unknown output kind {kind!r}")
    given = str(path)
    if not given.strip():
        raise InputError("the output folder name is empty")
    out = resolve(path)
    if out.exists() and not out.is_dir():
        raise InputError(f"output path {given} exists and is not a folder")
    cwd = Path.cwd().resolve()
    if out == cwd or out in cwd.parents:
        raise InputError(f"output folder {given} is the current folder or holds it; it would be replaced "
                         "as a whole: name a new folder")
    for item in inputs:
        src = resolve(item)
        if src == out or out in src.parents:
            raise InputError(f"output folder {given} holds the input {item}; it would be replaced as a whole: "
                             "name another folder")
    if out.is_dir():
        try:
            entries = {e.name for e in out.iterdir()}
        except OSError as exc:
            raise InputError(f"cannot use output folder {given}: {os_reason(exc)}") from None
        if not entries:
            return out
        if not set(OUTPUT_KINDS[kind]) <= entries or (kind == "model" and not zip_has_member(out / "model.npz", BUNDLE_MARKER)):
            shown = ", ".join(sorted(entries)[:3]) + (", ..." if len(entries) > 3 else "")
            raise InputError(f"output folder {given} exists and is not an anatoface {kind} folder "
                             f"(it holds {shown}); it would be replaced as a whole: name a new or empty "
                             "folder, or remove it first")
        foreign = _foreign_entries(out, kind)
        if foreign:
            shown = ", ".join(foreign[:3]) + (", ..." if len(foreign) > 3 else "")
            raise InputError(f"output folder {given} also holds {shown}, which anatoface did not write; the "
                             "folder would be replaced as a whole: move them out or name another folder")
    return out


@contextlib.contextmanager
def atomic_dir(path: str | Path, *, kind: str, inputs: Iterable[str | Path] = ()) -> Iterator[Path]:
    """Yield a temporary sibling folder; on success it replaces ``path`` as a whole.

    An existing ``path`` is only removed once the new folder is complete (it is
    first renamed aside, then deleted), so a failure leaves the old output intact. Only an
    earlier output of the same kind, or an empty folder, is ever replaced
    (:func:`check_output_dir`).

    Parameters
    ----------
    path : str or Path
        Final output folder.
    kind : {'model', 'database', 'prototype', 'layers'}
        What the folder will hold (see :data:`OUTPUT_KINDS`).
    inputs : iterable of paths
        Input files or folders of the command; ``path`` may not hold them.

    Raises
    ------
    InputError
        See :func:`check_output_dir`; also when the folder cannot be created or renamed
        (read-only or full file system, a mount point).
    """
    given = path
    path = check_output_dir(path, kind=kind, inputs=inputs)
    remove_stale_temporaries(path)  # what a run killed (SIGKILL) while writing here left behind
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}-", dir=path.parent))
    except OSError as exc:
        raise InputError(f"cannot write output folder {given}: {os_reason(exc)}") from None
    old = None
    _ACTIVE.add(tmp)
    try:
        try:
            yield tmp
        except OSError as exc:
            if isinstance(exc, (FileNotFoundError, IsADirectoryError, NotADirectoryError)):
                raise
            raise InputError(f"cannot write output folder {given}: {os_reason(exc)}") from None
        try:
            os.chmod(tmp, _umask_mode(0o777))
            if path.exists():
                old = Path(tempfile.mkdtemp(prefix=f".{path.name}-old-", dir=path.parent))
                os.replace(path, old / "x")
            os.replace(tmp, path)
        except OSError as exc:
            if old is not None and (old / "x").exists() and not path.exists():
                os.replace(old / "x", path)  # put the earlier output back
            raise InputError(f"cannot replace output folder {given}: {os_reason(exc)}") from None
    finally:
        _ACTIVE.discard(tmp)
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)


def _replace_together(tmps: list[Path], targets: list[Path], keep: dict[Path, Path]) -> None:
    """Rename each temporary file onto its target; if one rename fails, undo those done before.

    An existing target is first hard-linked to a hidden name beside it (recorded in ``keep``), so a
    rollback can put its earlier content back; where the file system has no hard links that
    target's rollback removes the new file instead. The last target needs no backup (no rename
    follows it that could fail), so a single output costs no extra link. The renames stay within
    each target's folder.
    """
    for target in targets[:-1]:
        if target.is_file():
            backup = target.with_name(f".{target.name}-{os.getpid()}-{id(keep):x}.old")
            with contextlib.suppress(OSError):
                os.link(target, backup)
                keep[target] = backup
                _ACTIVE.add(backup)
    done: list[Path] = []
    for tmp, target in zip(tmps, targets, strict=True):
        try:
            os.replace(tmp, target)
        except OSError as exc:
            for d in reversed(done):
                with contextlib.suppress(OSError):
                    if d in keep:
                        backup = keep.pop(d)
                        _ACTIVE.discard(backup)
                        os.replace(backup, d)
                    else:
                        d.unlink()
            raise InputError(f"cannot write {target}: {os_reason(exc)}") from None
        done.append(target)


@contextlib.contextmanager
def atomic_files(paths: Sequence[str | Path], *, inputs: Iterable[str | Path] = ()) -> Iterator[list[Path]]:
    """Temporary paths for several outputs, renamed onto them together when the block succeeds.

    Each temporary file lies beside its target (same folder, hidden name, same suffix, so
    writers that go by the extension still work) and is created before the block runs, so
    an unwritable folder fails before any work. Missing folders are created, and removed
    again when the block fails; on failure every temporary file is removed and the targets
    are left as they were, also when one of the final renames fails after others succeeded
    (those are undone).

    Parameters
    ----------
    paths : sequence of str or Path
        The final outputs (distinct files).
    inputs : iterable of paths
        Input files of the command; no output may be one of them.

    Yields
    ------
    list of Path
        One temporary path per target, in order.

    Raises
    ------
    InputError
        A target is a folder, is given twice, or its folder cannot be created or written.
    """
    targets = [Path(p) for p in paths]
    seen: set[Path] = set()
    sources = {resolve(i) for i in inputs}
    for p in targets:
        if p.is_dir():
            raise InputError(f"cannot write {p}: it is a folder")
        key = resolve(p)
        if key in seen:
            raise InputError(f"{p} would be written twice by one command")
        if key in sources:
            raise InputError(f"cannot write {p}: it is an input of this command; name another output")
        seen.add(key)
    created: list[Path] = []
    tmps: list[Path] = []
    keep: dict[Path, Path] = {}  # target -> hard link of its earlier content, for the rollback
    done = False
    try:
        for p in targets:
            try:
                missing = [d for d in (p.parent, *p.parent.parents) if not d.exists()]
                for d in reversed(missing):
                    with contextlib.suppress(FileExistsError):
                        d.mkdir()
                        created.append(d)
                fd, tmp = tempfile.mkstemp(prefix=f".{p.stem}-", suffix=p.suffix, dir=p.parent)
            except OSError as exc:
                raise InputError(f"cannot write {p}: {os_reason(exc)}") from None
            os.close(fd)
            tmps.append(Path(tmp))
            _ACTIVE.add(Path(tmp))
        try:
            yield list(tmps)
        except OSError as exc:  # a write into a temporary file (a full disk): name the real output
            name = None if exc.filename is None else Path(exc.filename)
            if name is not None and name not in tmps:
                raise  # another file (an input) failed: its own message names it
            what = " and ".join(str(t) for t, tmp in zip(targets, tmps, strict=True) if name in (None, tmp))
            raise InputError(f"cannot write {what}: {os_reason(exc)}") from None
        mode = _umask_mode()
        for tmp, target in zip(tmps, targets, strict=True):  # all first: a failure here changes nothing
            try:
                os.chmod(tmp, mode)
            except OSError as exc:
                raise InputError(f"cannot write {target}: {os_reason(exc)}") from None
        _replace_together(tmps, targets, keep)
        done = True
    finally:
        for tmp in [*tmps, *keep.values()]:
            _ACTIVE.discard(tmp)
            with contextlib.suppress(OSError):
                tmp.unlink()
        if not done:
            for d in reversed(created):
                with contextlib.suppress(OSError):
                    d.rmdir()
