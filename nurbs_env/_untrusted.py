"""Text from outside the process (JSON and TOML input, stored records): bounded nesting, no raw control characters.

* :data:`MAX_NESTING`: arrays and tables (objects) nested at most this deep in any JSON or TOML the package parses
  (scenario files, ``study.json`` and run records, ``--set``, ``--options``, ``--weights`` files). Python's parsers
  recurse per level, so a small file of many ``[`` would end in a ``RecursionError`` traceback (or exhaust the
  stack); :func:`check_nesting` refuses it first, in time linear in the text, naming the depth and the limit.
  A compare study's manifest and records nest 4 deep, a built-in scenario file 2.
* :func:`escape_controls`: control characters (ASCII and Unicode categories Cc and Cf, e.g. ESC, which starts a
  terminal escape sequence, or a right-to-left override) written as ``\\x1b`` / ``\\u202e``, so text read from a
  file (a failed run's error) cannot drive the terminal or disguise a report when printed.
"""

from __future__ import annotations

import json
import re
import unicodedata

__all__ = ["MAX_NESTING", "check_nesting", "escape_controls", "json_loads", "nesting_depth"]

MAX_NESTING = 32

_JSON_TOKENS = re.compile(r'"(?:[^"\\]|\\.)*"|[\[\]{}]', re.S)
_TOML_TOKENS = re.compile(r'"""(?:[^\\]|\\.)*?"""(?:"{0,2})|\'\'\'.*?\'\'\'(?:\'{0,2})|"(?:[^"\\\n]|\\.)*"|\'[^\'\n]*\''
                          r'|#[^\n]*|[\[\]{}]', re.S)  # multi-line strings may end in up to 2 more quotes


def nesting_depth(text: str, syntax: str = "json") -> int:
    """How deep arrays and tables nest in ``text`` (``syntax`` "json" or "toml"): the most ``[`` / ``{``
    open at once outside strings (and TOML comments); 0 for a scalar. A TOML table header ``[a]`` or
    ``[[a]]`` counts 1 or 2. Meant for text about to be parsed: on malformed text it may be off, where the
    parser then fails at once."""
    tokens = _TOML_TOKENS if syntax == "toml" else _JSON_TOKENS
    depth = deepest = 0
    for match in tokens.finditer(text):
        c = match.group()
        if c in "[{":
            depth += 1
            deepest = max(deepest, depth)
        elif c in "]}":
            depth = max(depth - 1, 0)
    return deepest


def check_nesting(text: str, what: str, syntax: str = "json") -> None:
    """Refuse ``text`` whose arrays and tables nest deeper than :data:`MAX_NESTING`.

    Raises:
        ValueError: ``"<what> nests arrays/tables N deep; at most MAX_NESTING are allowed"``.
    """
    depth = nesting_depth(text, syntax)
    if depth > MAX_NESTING:
        raise ValueError(f"{what} nests arrays/tables {depth} deep; at most {MAX_NESTING} are allowed")


def json_loads(text: str, what: str):
    """``json.loads(text)`` after :func:`check_nesting`; ``what`` names the text in the error.

    Raises:
        json.JSONDecodeError: malformed JSON (a ``ValueError``).
        ValueError: nested too deep (also where the parser would still recurse too far).
    """
    check_nesting(text, what)
    try:
        return json.loads(text)
    except RecursionError:
        raise ValueError(f"{what} nests arrays/objects too deep to parse (at most {MAX_NESTING} are allowed)") from None


def _escape(c: str) -> str:
    code = ord(c)
    return f"\\x{code:02x}" if code < 0x100 else f"\\u{code:04x}" if code < 0x10000 else f"\\U{code:08x}"


def escape_controls(text, *, keep: str = "") -> str:
    """``str(text)`` with every control character (categories Cc and Cf) but those in ``keep`` (e.g. ``"\\n"``)
    written as an escape: ``"\\x1b[2J"`` -> ``"\\\\x1b[2J"``. Printable text is unchanged."""
    text = str(text)
    if text.isprintable():  # no Cc or Cf in it: the common case, in C
        return text
    return "".join(_escape(c) if c not in keep and unicodedata.category(c) in ("Cc", "Cf") else c for c in text)
