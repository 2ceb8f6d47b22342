"""Strict ASCII PLY: the element counts of the header checked against the data before it is read.

trimesh's ASCII reader takes the tokens as they come: a header that over-counts, a truncated
face list or extra values are accepted silently (the binary reader refuses them). Here every
element instance must be one line with exactly its properties' tokens (a list property: its
count, then that many values), and there must be exactly as many lines as the header counts.
The check is vectorised over the bytes of the body (no Python loop per line for the usual
layouts: scalar properties, or one list property first, as ``vertex_indices``).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from ..errors import InputError
from ._gzip import read_bounded


def _header(raw: bytes, path: Path) -> tuple[str, list[tuple[str, int, list[bool]]], int] | None:
    end = re.search(rb"end_header[ \t]*\r?\n", raw[:1 << 20])
    if not raw.startswith(b"ply") or end is None:
        return None
    fmt = ""
    elements: list[tuple[str, int, list[bool]]] = []
    for line in raw[:end.start()].decode("latin-1").splitlines():
        w = line.split()
        if not w or w[0] in ("comment", "obj_info"):
            continue
        if w[0] == "format" and len(w) > 1:
            fmt = w[1]
        elif w[0] == "element" and len(w) == 3:
            try:
                n = int(w[2])
            except ValueError:
                raise InputError(f"{path}: a PLY element count that is not a number ({w[2]!r})") from None
            if n < 0:
                raise InputError(f"{path}: a PLY element count below zero ({n})")
            elements.append((w[1], n, []))
        elif w[0] == "property" and elements:
            elements[-1][2].append(len(w) > 1 and w[1] == "list")
    return fmt, elements, end.end()


def check_ascii_ply(path: Path) -> None:
    """Refuse an ASCII PLY whose data does not match its header (binary files are left to the reader).

    Raises
    ------
    InputError
        More or fewer lines than the header counts, or a line with the wrong number of values
        (a truncated list included), naming the element and the first bad line.

    Examples
    --------
    >>> import tempfile
    >>> p = Path(tempfile.mkdtemp()) / "t.ply"
    >>> _ = p.write_text("ply\\nformat ascii 1.0\\nelement vertex 3\\nproperty float x\\nproperty float y\\n"
    ...                  "property float z\\nelement face 1\\nproperty list uchar int vertex_indices\\nend_header\\n"
    ...                  "0 0 0\\n1 0 0\\n0 1 0\\n3 0 1\\n")
    >>> check_ascii_ply(p)
    Traceback (most recent call last):
    ...
    anatoface.errors.InputError: ...t.ply: a PLY face on line 13 has 3 values, 4 expected (a truncated list?)
    """
    with open(path, "rb") as fh:
        if fh.read(3) != b"ply":
            return
    raw = read_bounded(path)
    head = _header(raw, path)
    if head is None or head[0] != "ascii":
        return
    _, elements, start = head
    b = np.frombuffer(raw, np.uint8)[start:]
    header_lines = raw[:start].count(b"\n")
    nl = b == 10
    space = (b == 32) | (b == 9) | (b == 13) | nl
    starts = np.flatnonzero(~space & np.concatenate([[True], space[:-1]]))  # the first byte of each token
    line_of = np.concatenate([[0], np.cumsum(nl)])[starts]  # 0-based line of each token in the body
    # line_of is sorted: the tokens of a line are a run (no sort needed)
    first_tok = np.flatnonzero(np.concatenate([[True], line_of[1:] != line_of[:-1]])) if len(line_of) \
        else np.zeros(0, np.int64)
    lines = line_of[first_tok]
    per_line = np.diff(np.append(first_tok, len(line_of)))
    expected = sum(n for _, n, _ in elements)
    if len(lines) != expected:
        what = "more" if len(lines) > expected else "fewer"
        raise InputError(f"{path}: the PLY data has {len(lines)} lines of values, {what} than the {expected} "
                         "its header counts (a truncated or damaged file?)")
    o = 0
    for name, n, props in elements:
        counts = per_line[o:o + n]
        if not any(props):
            bad = np.flatnonzero(counts != len(props))
        elif props[0] and sum(props) == 1:  # one list first: its length is the first token
            first = _first_integers(b, starts[first_tok[o:o + n]])
            bad = np.flatnonzero((first < 0) | (counts != 1 + first + len(props) - 1))
        else:  # rare layouts (several lists): line by line
            bad = _bad_lines_slow(raw, start, b, starts, first_tok[o:o + n], counts, props)
        if len(bad):
            k = int(bad[0])
            lineno = header_lines + int(lines[o + k]) + 1
            exp = _expected_text(b, starts[first_tok[o + k]], props)
            if exp is None:
                raise InputError(f"{path}: a PLY {name} on line {lineno} whose list count is not a "
                                 "non-negative integer")
            raise InputError(f"{path}: a PLY {name} on line {lineno} has {int(counts[k])} values, {exp} expected"
                             f"{' (a truncated list?)' if any(props) else ''}")
        o += n


def _first_integers(b: np.ndarray, pos: np.ndarray) -> np.ndarray:
    """The non-negative integers whose tokens start at ``pos`` (``-1`` where a token is not one)."""
    width = 10
    idx = np.minimum(pos[:, None] + np.arange(width), len(b) - 1)
    win = b[idx].astype(np.int64)
    win[pos[:, None] + np.arange(width) >= len(b)] = 32
    digit = (win >= 48) & (win <= 57)
    run = np.cumprod(digit, axis=1).astype(bool)
    ends_ok = ~digit[:, -1] | ~run[:, -1]  # the token is shorter than the window
    nxt = np.take_along_axis(win, run.sum(axis=1, keepdims=True).clip(max=width - 1), axis=1)[:, 0]
    sep_ok = np.isin(nxt, (32, 9, 13, 10)) | (run.sum(axis=1) == width)
    val = np.zeros(len(pos), np.int64)
    for k in range(width):
        val = np.where(run[:, k], val * 10 + (win[:, k] - 48), val)
    return np.where(run[:, 0] & ends_ok & sep_ok, val, -1)


def _bad_lines_slow(raw: bytes, start: int, b, starts, first_tok, counts, props) -> np.ndarray:
    ends = np.append(starts[first_tok[1:]], len(b)) if len(first_tok) else np.zeros(0, np.int64)
    bad = []
    for k, (s, e) in enumerate(zip(starts[first_tok], ends, strict=True)):
        toks = raw[start + int(s):start + int(e)].split()
        i = 0
        for is_list in props:
            if i >= len(toks):
                i = -1
                break
            if is_list:
                try:
                    i += 1 + int(toks[i])
                except ValueError:
                    i = -1
                    break
            else:
                i += 1
        if i != len(toks):
            bad.append(k)
    return np.asarray(bad, dtype=np.int64)


def _expected_text(b: np.ndarray, pos: int, props: list[bool]) -> str | None:
    if not any(props):
        return str(len(props))
    if props[0] and sum(props) == 1:
        n = int(_first_integers(b, np.array([pos]))[0])
        return str(1 + n + len(props) - 1) if n >= 0 else None
    return "another number of"
