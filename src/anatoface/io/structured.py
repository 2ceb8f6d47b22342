"""JSON and TOML input read without trust: one loader for every such file the tool reads.

Every JSON or TOML input (landmark files, ``--activations``, ``--captured``, ``--config``,
the batch journal, a model's metadata, a GLB's JSON chunk) goes through :func:`loads_json` /
:func:`load_json` or :func:`loads_toml` / :func:`load_toml`, which turn each way a file can be
unusable into one :class:`~anatoface.errors.InputError` line:

* not UTF-8, not valid JSON/TOML (with the parser's position);
* nested deeper than ``max_depth`` (:mod:`.limits`; ``[`` × 200 000 no longer escapes as a
  ``RecursionError`` traceback), as ``INPUT_TOO_LARGE``;
* a key given twice in one JSON object (JSON parsers silently keep the last; TOML forbids it);
* a file larger than ``max_input_mib``.

:func:`capped` shortens the lists that error messages quote ("a, b, c and 995 more"), so a
file of 10⁶ bad names gives a line, not megabytes.
"""

from __future__ import annotations

import json
import tomllib
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from ..errors import InputError
from ._gzip import read_bounded
from .limits import current_limits

#: names an error message quotes before "and N more"
MAX_QUOTED = 8


def capped(items: Iterable[object], n: int = MAX_QUOTED, *, quote: bool = True) -> str:
    """The first ``n`` items joined by commas, then ``and K more``.

    Examples
    --------
    >>> capped(["a", "b"])
    "'a', 'b'"
    >>> capped(range(100), 3, quote=False)
    '0, 1, 2 and 97 more'
    """
    items = list(items)
    shown = [repr(str(x)) if quote else str(x) for x in items[:n]]
    more = len(items) - len(shown)
    return ", ".join(shown) + (f" and {more} more" if more > 0 else "")


def _depth(doc: Any) -> int:
    """The nesting depth of lists/dicts in ``doc`` (iterative: no recursion limit)."""
    deepest, stack = 0, [(doc, 1)]
    while stack:
        x, d = stack.pop()
        if isinstance(x, dict):
            x = list(x.values())
        if isinstance(x, list):
            deepest = max(deepest, d)
            stack.extend((y, d + 1) for y in x if isinstance(y, (list, dict)))
    return deepest


def _no_duplicates(source: str):
    def hook(pairs: list[tuple[str, Any]]) -> dict:
        out: dict = {}
        for k, v in pairs:
            if k in out:
                raise InputError(f"{source}: the key {k!r} appears twice in one object")
            out[k] = v
        return out

    return hook


def _text(raw: str | bytes, source: str | Path) -> str:
    """``raw`` as text (bytes decoded as UTF-8, a BOM allowed)."""
    if isinstance(raw, str):
        return raw
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise InputError(f"{source}: not UTF-8 text") from None


def _check_depth(doc: Any, source: str, what: str) -> Any:
    lim = current_limits()
    if _depth(doc) > lim.max_depth:
        raise lim.too_large(f"{source}: {what} nested more than {lim.max_depth} deep", "max_depth")
    return doc


def loads_json(text: str | bytes, source: str | Path, *, allow_duplicates: bool = False) -> Any:
    """Parse JSON text, every failure one :class:`InputError` line naming ``source``.

    Parameters
    ----------
    text : str or bytes
        The document (bytes are decoded as UTF-8, a BOM allowed).
    source : str or Path
        Named in errors (a path, or e.g. ``"--activations x.json"``).
    allow_duplicates : bool
        Keep the last value of a repeated key instead of refusing it.

    Raises
    ------
    InputError
        Not UTF-8, not JSON, a repeated key.
    InputTooLargeError
        Nested more than ``max_depth`` deep.

    Examples
    --------
    >>> loads_json('{"a": [1, 2]}', "x.json")
    {'a': [1, 2]}
    >>> loads_json('{"a": 1, "a": 2}', "x.json")
    Traceback (most recent call last):
    ...
    anatoface.errors.InputError: x.json: the key 'a' appears twice in one object
    >>> loads_json("[" * 100000, "x.json")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    anatoface.errors.InputTooLargeError: x.json: JSON nested too deep to parse (INPUT_TOO_LARGE: ...)
    """
    text = _text(text, source)
    try:
        doc = json.loads(text, object_pairs_hook=None if allow_duplicates else _no_duplicates(str(source)))
    except RecursionError:
        raise current_limits().too_large(f"{source}: JSON nested too deep to parse", "max_depth") from None
    except ValueError as exc:
        if isinstance(exc, InputError):
            raise
        raise InputError(f"{source}: not valid JSON ({' '.join(str(exc).split())})") from None
    return _check_depth(doc, str(source), "JSON")


def loads_toml(text: str | bytes, source: str | Path) -> dict:
    """Parse TOML text, every failure one :class:`InputError` line naming ``source``.

    Raises
    ------
    InputError
        Not UTF-8, not TOML (tomllib refuses repeated keys).
    InputTooLargeError
        Nested more than ``max_depth`` deep.

    Examples
    --------
    >>> loads_toml("a = 1", "x.toml")
    {'a': 1}
    """
    text = _text(text, source)
    try:
        doc = tomllib.loads(text)
    except RecursionError:
        raise current_limits().too_large(f"{source}: TOML nested too deep to parse", "max_depth") from None
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{source}: not valid TOML ({' '.join(str(exc).split())})") from None
    return _check_depth(doc, str(source), "TOML")


def _read(path: Path, what: str, kind: str) -> str:
    """The text of the ``kind`` (``'JSON'``, ``'TOML'``) file ``path``, named ``what`` in the errors."""
    if path.is_dir():
        raise InputError(f"{what} {path} is a folder, not a {kind} file")
    if not path.exists():
        raise InputError(f"{what} {path} does not exist")
    if not path.is_file():
        raise InputError(f"{what} {path} is not a regular file")
    try:
        raw = read_bounded(path)
    except OSError as exc:
        raise InputError(f"{what} {path} cannot be read ({(exc.strerror or str(exc)).lower()})") from None
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise InputError(f"{what} {path} is not UTF-8 text") from None


def load_json(path: str | Path, *, what: str = "file", allow_duplicates: bool = False) -> Any:
    """:func:`loads_json` of a file (missing, a folder, unreadable or too large: one line each)."""
    path = Path(path)
    return loads_json(_read(path, what, "JSON"), path, allow_duplicates=allow_duplicates)


def load_toml(path: str | Path, *, what: str = "file") -> dict:
    """:func:`loads_toml` of a file (missing, a folder, unreadable or too large: one line each)."""
    path = Path(path)
    return loads_toml(_read(path, what, "TOML"), path)


__all__ = ["MAX_QUOTED", "capped", "load_json", "load_toml", "loads_json", "loads_toml"]
