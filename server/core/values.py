"""The rules every value from outside meets before anything keeps it: one for text, one for numbers.

Text is kept only if it is encodable UTF-8 and holds no character that hides what it says:
no lone surrogate (legal in JSON text, unencodable in UTF-8: the database's insert fails), no NUL
(PostgreSQL's text cannot hold one), no other control character but tab, newline and carriage
return, no bidirectional control (U+202E makes "txt.exe" read "exe.txt"), no invisible format
character (zero-width space, word joiner, BOM) and no noncharacter. Zero-width joiner and
non-joiner are kept: Persian, Indic scripts and emoji sequences need them.

An integer is kept only within the 64-bit range every database's BIGINT holds (SQLite refuses a
larger one at the insert); JSON booleans are not numbers (``server.api.schemas`` is strict).
"""

from __future__ import annotations

import json
import math
import re
from typing import Any

INT64_MIN, INT64_MAX = -(2**63), 2**63 - 1
MAX_DEPTH = 64  # of a JSON body's nesting: deep enough for every schema, far from the parser's recursion limit

_FORBIDDEN = re.compile(
    "["
    "\x00-\x08\x0b\x0c\x0e-\x1f\x7f-\x9f"  # control characters but tab, newline, carriage return
    "\ud800-\udfff"  # surrogates: alone, no UTF-8 can encode them
    "\u00ad\u061c\u180e\u200b\u200e\u200f\u202a-\u202e\u2060-\u2064\u2066-\u206f"  # bidi and invisible format
    "\ufeff\ufff9-\ufffb\ufffe\uffff"  # BOM, interlinear annotation, noncharacters
    "]"
)


# What no database can store at all: the storage's last line (``storage.db``) refuses only this,
# so that a library's message with a control character in it still lands in a failed job's log.
_UNSTORABLE = re.compile("[\x00\ud800-\udfff]")


def text_problem(text: str, storable_only: bool = False) -> str | None:
    """Why ``text`` may not be kept ("holds U+202E, a bidirectional control"), or None;
    ``storable_only``: only what a database cannot store (NUL, a lone surrogate)."""
    found = (_UNSTORABLE if storable_only else _FORBIDDEN).search(text)
    if found is None:
        return None
    char = found.group()
    code = ord(char)
    if code == 0:
        kind = "NUL"
    elif 0xD800 <= code <= 0xDFFF:
        kind = "a lone surrogate, which UTF-8 cannot encode"
    elif code < 0x20 or 0x7F <= code <= 0x9F:
        kind = "a control character"
    elif char in "\u061c\u200e\u200f" or 0x202A <= code <= 0x202E or 0x2066 <= code <= 0x2069:
        kind = "a bidirectional control"
    else:
        kind = "an invisible format character"
    return f"holds U+{code:04X} ({kind}) at character {found.start()}"


def int_problem(value: int) -> str | None:
    if INT64_MIN <= value <= INT64_MAX:
        return None
    digits = len(str(abs(value)))
    return f"an integer of {digits} digits is outside the 64-bit integers (at most {INT64_MAX})"


class ValueRefused(ValueError):
    """A value that breaks the rules, with where it was (``("body", "tags", 0)``) and why."""

    def __init__(self, loc: tuple[str | int, ...], problem: str) -> None:
        super().__init__(f"{'.'.join(map(str, loc))}: {problem}")
        self.loc, self.problem = loc, problem


def value_problem(
    value: Any, loc: tuple[str | int, ...] = (), finite: bool = True, storable_only: bool = False
) -> ValueRefused | None:
    """The first place in ``value`` (decoded JSON: dicts, lists, scalars) that breaks a rule: a
    text, a key or an integer outside its rule, a float that is not finite (unless not
    ``finite``: a stored metric may be NaN), nesting past MAX_DEPTH. Iterative: a nesting the
    parser allowed cannot exhaust the stack here. ``storable_only``: the text rule's NUL and lone
    surrogates only (``text_problem``)."""
    stack: list[tuple[Any, tuple[str | int, ...]]] = [(value, loc)]
    while stack:
        item, where = stack.pop()
        if len(where) - len(loc) > MAX_DEPTH:
            return ValueRefused(where[: len(loc) + 3], f"nested deeper than {MAX_DEPTH} levels")
        if isinstance(item, str):
            problem = text_problem(item, storable_only)
        elif isinstance(item, bool) or item is None:
            problem = None
        elif isinstance(item, int):
            problem = int_problem(item)
        elif isinstance(item, _Constant):
            problem = f"{item.name} is not a JSON number"
        elif isinstance(item, float):
            problem = None if math.isfinite(item) or not finite else f"{item} is not a finite number"
        elif isinstance(item, dict):
            for key, sub in item.items():
                # JSON writes a number's key as its digits: only text keys can break the rule
                if isinstance(key, str) and (key_problem := text_problem(key, storable_only)) is not None:
                    return ValueRefused(where, f"a key {key_problem}")
                stack.append((sub, (*where, key)))
            continue
        elif isinstance(item, list):
            if item and all(type(x) is float for x in item):  # a row of samples: finite is all to check
                if finite and not all(map(math.isfinite, item)):
                    bad = next(i for i, x in enumerate(item) if not math.isfinite(x))
                    return ValueRefused((*where, bad), f"{item[bad]} is not a finite number")
                continue
            stack.extend((sub, (*where, i)) for i, sub in enumerate(item))
            continue
        else:
            problem = None  # bytes, arrays, dates: no text of the rule's
        if problem is not None:
            return ValueRefused(where, problem)
    return None


def _no_duplicate_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    result = dict(pairs)
    if len(result) != len(pairs):
        seen: set[str] = set()
        duplicate = next(k for k, _ in pairs if k in seen or seen.add(k))  # type: ignore[func-returns-value]
        raise ValueRefused(("body",), f"the key {json.dumps(duplicate)} appears twice (which one is meant?)")
    return result


class _Constant(float):
    """NaN or ±Infinity as Python's JSON reads them: kept where it stands in the body, for
    ``value_problem`` to refuse naming that place (JSON has no such numbers)."""

    name = ""


def _constant(name: str) -> _Constant:
    constant = _Constant(name)
    constant.name = name
    return constant


def load_json(text: bytes | str, loc: tuple[str | int, ...] = ("body",)) -> Any:
    """``text`` parsed as JSON, or ValueRefused naming where and why: not UTF-8 or not JSON, a key
    twice, NaN or Infinity (Python's JSON reads them; JSON has no such numbers), then every value
    held to the rules (``value_problem``)."""
    try:
        decoded = text.decode("utf-8") if isinstance(text, bytes) else text
    except UnicodeDecodeError as error:
        raise ValueRefused(loc, f"is not UTF-8 (byte {error.start})") from None
    try:
        value = json.loads(decoded, object_pairs_hook=_no_duplicate_keys, parse_constant=_constant)
    except ValueRefused as parse_refusal:
        raise ValueRefused(loc, parse_refusal.problem) from None
    except RecursionError:
        raise ValueRefused(loc, f"nested deeper than {MAX_DEPTH} levels") from None
    except json.JSONDecodeError as error:
        raise ValueRefused(loc, f"is not valid JSON ({error.msg} at character {error.pos})") from None
    refused = value_problem(value, loc)
    if refused is not None:
        raise refused
    return value
