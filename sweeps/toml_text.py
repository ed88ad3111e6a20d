"""A sweep's configuration document written back as TOML (the REST API's body is the same document as JSON).

Only what a configuration holds: tables, strings, booleans, numbers, lists and inline
tables. ``tomllib.loads(dumps(doc)) == doc`` for every document it accepts.
"""

from __future__ import annotations

import json
import math
import re
from typing import Any

from control_core.validation import ParameterError

_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def _string(where: str, text: str) -> str:
    """A TOML basic string: JSON's escapes, with characters beyond U+FFFF written as they are.

    (``json.dumps`` writes an emoji as a surrogate pair, which TOML does not accept, and
    leaves DEL unescaped, which TOML requires escaped.)
    """
    if any(0xD800 <= ord(c) <= 0xDFFF for c in text):
        raise ParameterError(where, "must be text (it holds a lone surrogate)")
    return json.dumps(text, ensure_ascii=False).replace("\x7f", "\\u007f")


def _key(key: str) -> str:
    return key if _BARE_KEY.match(key) else _string(key, key)


def _value(where: str, value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ParameterError(where, f"must be a finite number, got {value!r}")
        return repr(value)
    if isinstance(value, str):
        return _string(where, value)
    if isinstance(value, list):
        return "[" + ", ".join(_value(f"{where}.{i}", v) for i, v in enumerate(value)) + "]"
    if isinstance(value, dict):
        items = [f"{_key(str(k))} = {_value(f'{where}.{k}', v)}" for k, v in value.items()]
        return "{ " + ", ".join(items) + " }" if items else "{}"
    raise ParameterError(where, f"must be a number, string, boolean, list or table, got {value!r}")


def dumps(doc: dict[str, Any]) -> str:
    """TOML text of ``doc``: its tables as ``[name]`` sections, nested tables inline.

    Raises:
        ParameterError: A value TOML cannot hold (null, NaN), named by its dotted path.
    """
    lines: list[str] = []
    for name, table in doc.items():
        if not isinstance(table, dict):
            raise ParameterError(name, f"must be a table, got {table!r}")
        lines.append(f"[{_key(name)}]")
        lines += [f"{_key(str(k))} = {_value(f'{name}.{k}', v)}" for k, v in table.items()]
        lines.append("")
    return "\n".join(lines)
