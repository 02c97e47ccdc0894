"""The one guarded YAML loader of the package (scenario files, mapping scenarios, recorded attachments).

A YAML file is read as untrusted input, within documented bounds and before anything
is built from it:

* at most :data:`~.limits.MAX_FILE_BYTES` bytes, valid UTF-8;
* no anchors or aliases (``&a`` / ``*a``: an alias bomb expands without bound),
  no tags other than the standard ones;
* nested at most :data:`~.limits.MAX_YAML_DEPTH` deep, at most
  :data:`~.limits.MAX_YAML_NODES` nodes — checked on the parser's events, before
  the (recursive) composer runs;
* numbers as a user writes them: the YAML 1.2 core schema's floats (``1e6``, ``1.0e6``,
  ``.5``, ``-2.5E-3``), which PyYAML's YAML 1.1 rules read as strings.

Every failure is a :class:`YamlError` with a one-line reason (and the line, where known).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import yaml

from .limits import MAX_FILE_BYTES, MAX_YAML_DEPTH, MAX_YAML_NODES

try:  # libyaml where it is installed (several times faster), the pure-Python parser otherwise
    from yaml import CSafeLoader as _BaseLoader
except ImportError:  # pragma: no cover - depends on how PyYAML was built
    from yaml import SafeLoader as _BaseLoader


class YamlError(ValueError):
    """A YAML text that the package refuses to read; the message says why."""


class _Loader(_BaseLoader):  # type: ignore[misc, valid-type]
    """SafeLoader with YAML 1.2 floats (the resolver table is this class's own copy)."""


# YAML 1.2 core schema float (plus the 1.1 forms PyYAML already knows)
_FLOAT_12 = re.compile(
    r"""^(?:[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?
        |[-+]?\.(?:inf|Inf|INF)
        |\.(?:nan|NaN|NAN))$""",
    re.X,
)
_INT_12 = re.compile(r"^[-+]?[0-9]+$")
_Loader.yaml_implicit_resolvers = {k: list(v) for k, v in _BaseLoader.yaml_implicit_resolvers.items()}
_Loader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT_12, list("-+0123456789."))


def _construct_float(loader: yaml.SafeLoader, node: yaml.ScalarNode) -> float | int:
    text = loader.construct_scalar(node)
    if _INT_12.match(text):  # "10" stays an integer even where the float rule matched first
        return int(text)
    return yaml.SafeLoader.construct_yaml_float(loader, node)


_Loader.add_constructor("tag:yaml.org,2002:float", _construct_float)

_STANDARD_TAGS = {
    None, "!", "tag:yaml.org,2002:str", "tag:yaml.org,2002:int", "tag:yaml.org,2002:float",
    "tag:yaml.org,2002:bool", "tag:yaml.org,2002:null", "tag:yaml.org,2002:seq", "tag:yaml.org,2002:map",
}


def _where(event: yaml.Event) -> str:
    mark = getattr(event, "start_mark", None)
    return f" at line {mark.line + 1}" if mark is not None else ""


def _check_events(text: str, what: str) -> None:
    """Depth, size, aliases and tags, from the parser's event stream (no recursion)."""
    depth = nodes = 0
    for event in yaml.parse(text, Loader=_Loader):
        if isinstance(event, yaml.AliasEvent):
            raise YamlError(f"{what}: YAML aliases (*name) are not accepted{_where(event)}")
        if isinstance(event, (yaml.ScalarEvent, yaml.SequenceStartEvent, yaml.MappingStartEvent)):
            if event.anchor is not None:
                raise YamlError(f"{what}: YAML anchors (&name) are not accepted{_where(event)}")
            if event.tag not in _STANDARD_TAGS:
                raise YamlError(f"{what}: YAML tag {event.tag!r} is not accepted{_where(event)}")
            nodes += 1
            if nodes > MAX_YAML_NODES:
                raise YamlError(f"{what}: more than {MAX_YAML_NODES:,} YAML nodes")
        if isinstance(event, (yaml.SequenceStartEvent, yaml.MappingStartEvent)):
            depth += 1
            if depth > MAX_YAML_DEPTH:
                raise YamlError(f"{what}: YAML nested deeper than {MAX_YAML_DEPTH} levels{_where(event)}")
        elif isinstance(event, (yaml.SequenceEndEvent, yaml.MappingEndEvent)):
            depth -= 1


def loads(data: str | bytes, what: str = "YAML text") -> Any:
    """Parse one YAML document within the package's limits; raises :class:`YamlError`."""
    if isinstance(data, (bytes, bytearray, memoryview)):
        raw = bytes(data)
        if len(raw) > MAX_FILE_BYTES:
            raise YamlError(f"{what} is {len(raw):,} bytes; at most {MAX_FILE_BYTES:,} are accepted")
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise YamlError(f"{what} is not UTF-8 text (byte {exc.start})") from None
    else:
        text = data
        if len(text) > MAX_FILE_BYTES:
            raise YamlError(f"{what} is {len(text):,} characters; at most {MAX_FILE_BYTES:,} bytes are accepted")
    if "\x00" in text:
        raise YamlError(f"{what} contains NUL characters (not a text file)")
    try:
        _check_events(text, what)
        return yaml.load(text, Loader=_Loader)  # a SafeLoader subclass: no arbitrary objects
    except YamlError:
        raise
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None)
        raise YamlError(f"{what} is not valid YAML{where}" + (f": {problem}" if problem else "")) from None
    except (RecursionError, MemoryError, ValueError, OverflowError) as exc:
        raise YamlError(f"{what} cannot be read: {type(exc).__name__}") from None


def load_file(path: str | Path, what: str | None = None) -> Any:
    """Read and parse a YAML file within the limits (the size is checked before reading)."""
    p = Path(path)
    label = what or f"file {str(p)!r}"
    try:
        size = p.stat().st_size
        if not p.is_file():
            raise YamlError(f"{label} is not a regular file")
        if size > MAX_FILE_BYTES:
            raise YamlError(f"{label} is {size:,} bytes; at most {MAX_FILE_BYTES:,} are accepted")
        with open(p, "rb") as fh:
            raw = fh.read(MAX_FILE_BYTES + 1)
    except FileNotFoundError:
        raise YamlError(f"{label} does not exist") from None
    except OSError as exc:
        raise YamlError(f"{label} cannot be read: {exc.strerror}") from None
    return loads(raw, label)
