"""XML documents parsed without trust: no internal DTD, no entity declarations.

The standard library's parser expands internal entities (the "billion laughs" file) as far as
the installed expat allows; rather than rely on that version, a document whose ``<!DOCTYPE``
has an internal subset, or that declares an entity, is refused, as ``defusedxml`` does. A bare
``<!DOCTYPE X3D PUBLIC "..." "...">`` (the usual X3D header) is accepted: external DTDs are
never fetched. Face data formats (X3D, VTK XML, MeshLab ``.pp``) never need more.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
import xml.parsers.expat
from pathlib import Path

from ..errors import InputError


class _Prolog(Exception):
    """Raised by the pre-scan when the root element starts: the prolog is over."""


def _refuse(*_args) -> None:
    raise InputError("declares entities")


def _doctype(_name, _system_id, _public_id, has_internal_subset) -> None:
    if has_internal_subset:  # a bare <!DOCTYPE X3D PUBLIC ...> (X3D's usual header) is harmless: never fetched
        raise InputError("declares a DTD")


def _stop(*_args) -> None:
    raise _Prolog


def check_no_dtd(raw: bytes | str, path: Path, what: str) -> None:
    """Refuse an XML document with an internal DTD or an ``<!ENTITY`` declaration (only its prolog is scanned).

    Raises
    ------
    InputError
        The document declares a DTD or entities, or its prolog is not XML.
    """
    p = xml.parsers.expat.ParserCreate()
    p.StartDoctypeDeclHandler = _doctype
    p.EntityDeclHandler = _refuse
    p.StartElementHandler = _stop
    try:
        p.Parse(raw, True)
    except _Prolog:
        return
    except InputError:
        raise InputError(f"{path}: an {what} file that declares a DTD or entities; such files are refused "
                         "(remove the <!DOCTYPE ...> part)") from None
    except (xml.parsers.expat.ExpatError, ValueError, LookupError) as exc:
        raise InputError(f"{path}: not a readable {what} file ({exc})") from None


def parse_xml(raw: bytes | str, path: Path, what: str) -> ET.Element:
    """The root element of ``raw``, refused when it declares a DTD or is not well-formed.

    Parameters
    ----------
    raw : bytes or str
        The document.
    path : Path
        Named in errors.
    what : str
        The format, named in errors (``"X3D"``, ``"VTK XML"``, ``"MeshLab .pp"``).

    Raises
    ------
    InputError
        A DTD or entity declaration, or XML that is not well-formed.

    Examples
    --------
    >>> parse_xml(b"<a><b/></a>", Path("x.xml"), "test").tag
    'a'
    >>> parse_xml(b'<!DOCTYPE a [<!ENTITY e "x">]><a>&e;</a>', Path("x.xml"), "test")
    Traceback (most recent call last):
    ...
    anatoface.errors.InputError: x.xml: an test file that declares a DTD or entities; such files are refused (remove the <!DOCTYPE ...> part)
    """
    check_no_dtd(raw, path, what)
    try:
        return ET.fromstring(raw)
    except (ET.ParseError, LookupError, ValueError) as exc:  # LookupError: an unknown declared encoding
        raise InputError(f"{path}: not a readable {what} file ({exc})") from None
