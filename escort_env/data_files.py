"""Reading a YAML or JSON file a user hands the package (a scenario, a configuration) defensively.

A file of these is a few hundred bytes of plain data. So one is read only if it is at most
``MAX_BYTES``, UTF-8, YAML without anchors and aliases (expanding them is how a few hundred
bytes become gigabytes) and without tags beyond the safe loader's, without a key twice in one
mapping (the last one would silently win), and nested at most ``MAX_DEPTH`` deep. Anything else
is one ``ValueError`` that names the file and what is wrong.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import yaml

__all__ = ["MAX_BYTES", "MAX_DEPTH", "read_data_file", "parse_yaml"]

#: the largest file read [bytes]
MAX_BYTES = 1 << 20
#: the deepest nesting of mappings and lists accepted (a scenario nests four deep)
MAX_DEPTH = 32


class _StrictLoader(yaml.SafeLoader):
    """PyYAML's safe loader without aliases (``*name``) and without duplicate keys."""

    def compose_node(self, parent, index):
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()
            raise yaml.YAMLError(f"aliases (*{event.anchor}) are not allowed, at {event.start_mark}")
        return super().compose_node(parent, index)

    def construct_mapping(self, node, deep=False):
        seen = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)
            if isinstance(key, (str, int, float, bool)) and key in seen:
                raise yaml.YAMLError(f"the key {key!r} appears twice in one mapping, at {key_node.start_mark}")
            seen.add(key)
        return super().construct_mapping(node, deep=deep)


# YAML 1.1 (PyYAML) reads ``1e5`` or ``-2E-3``, scientific notation without a dot, as a string;
# YAML 1.2 and JSON read them as numbers, as does every user who writes one.
_StrictLoader.yaml_implicit_resolvers = {k: list(v) for k, v in yaml.SafeLoader.yaml_implicit_resolvers.items()}
_StrictLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float", re.compile(r"^[-+]?[0-9][0-9_]*[eE][-+]?[0-9]+$"), list("-+0123456789")
)


def parse_yaml(text: str) -> Any:
    """``text`` read by the strict loader of this module (no aliases, no duplicate keys,
    scientific notation as numbers); ``yaml.YAMLError`` or ``RecursionError`` on bad text."""
    return yaml.load(text, Loader=_StrictLoader)


def _no_duplicates(pairs: list[tuple[str, Any]]) -> dict:
    out = {}
    for key, value in pairs:
        if key in out:
            raise ValueError(f"the key {key!r} appears twice in one object")
        out[key] = value
    return out


def _depth(data: Any) -> int:
    """How deep ``data`` nests (iteratively: a deep file must not exhaust the stack here either)."""
    deepest, stack = 0, [(data, 1)]
    while stack:
        node, depth = stack.pop()
        if isinstance(node, dict):
            children = node.values()
        elif isinstance(node, list):
            children = node
        else:
            continue
        deepest = max(deepest, depth)
        if deepest > MAX_DEPTH:
            break
        stack.extend((child, depth + 1) for child in children)
    return deepest


def read_data_file(path: str | Path, what: str) -> Any:
    """The data of the YAML or JSON (by suffix: ``.json``, else YAML) file ``path``, a ``what``
    (e.g. "scenario file") for the messages; the module docstring says what is refused."""
    path = Path(path)
    if not path.exists():
        raise ValueError(f"{what} {str(path)!r} does not exist")
    if not path.is_file():
        raise ValueError(f"{what} {str(path)!r} is not a file")
    size = path.stat().st_size
    if size > MAX_BYTES:
        raise ValueError(f"{what} {str(path)!r} is {size} bytes; at most {MAX_BYTES} are read")
    try:
        text = path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as err:
        raise ValueError(f"{what} {str(path)!r} is not UTF-8 text ({err.reason} at byte {err.start})") from None
    kind = "JSON" if path.suffix.lower() == ".json" else "YAML"
    try:
        if kind == "JSON":
            data = json.loads(text, object_pairs_hook=_no_duplicates)
        else:
            data = parse_yaml(text)
    except RecursionError:
        raise ValueError(f"{what} {str(path)!r} nests deeper than {MAX_DEPTH} levels") from None
    except (ValueError, yaml.YAMLError) as err:  # json.JSONDecodeError is a ValueError
        raise ValueError(f"{what} {str(path)!r} is not valid {kind}: {err}") from None
    if _depth(data) > MAX_DEPTH:
        raise ValueError(f"{what} {str(path)!r} nests deeper than {MAX_DEPTH} levels")
    return data
