"""One config for a run: the reader's, the odometry's and the point-cloud sequence's options as
dataclasses derived from their option tables, and a YAML file of them.

Each option is defined once: the reader's and the odometry's in C++ (``visit_options`` beside
their structs, read here through ``_core.options``), the ROS 2 bag options in ``io.BAG_OPTIONS``
and the sequence options in ``sequence.SEQUENCE_OPTIONS``. The YAML file's sections are
``reader:``, ``odometry:`` and ``sequence:``, its keys the option names (docs/config.md)::

    from lidarnn import config

    cfg = config.load("run.yaml")
    odom = lidarnn.Odometry(**cfg.odometry.to_dict())
    print(config.dump(cfg))
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import os
from pathlib import Path
from typing import NamedTuple, Optional

from . import _core
from ._compat import warn_renamed
from .io import BAG_OPTIONS, RENAMED as READER_RENAMED
from .sequence import SEQUENCE_OPTIONS


class Option(NamedTuple):
    """One option: its name (the keyword, the YAML key, the CLI flag without ``--``), its type
    ("bool", "int", "float", "str", or "list": numbers or a file), default and doc."""

    name: str
    type: str
    default: object
    doc: str


#: Every option of each section, in order.
TABLES: dict[str, list[Option]] = {
    "reader": [Option(*row) for row in [*_core.options("reader"), *BAG_OPTIONS]],
    "odometry": [Option(*row) for row in _core.options("odometry")],
    "sequence": [Option(*row) for row in SEQUENCE_OPTIONS],
}

#: Deprecated option names per section (old -> new), accepted with a DeprecationWarning.
RENAMED: dict[str, dict[str, str]] = {
    "reader": dict(READER_RENAMED),
    "odometry": {},
    "sequence": {},
}

_PY_TYPES = {"bool": bool, "int": int, "float": float, "str": str, "list": list}
_WANT = {
    "bool": "true or false",
    "int": "an integer",
    "float": "a number",
    "str": "a string",
    "list": "a list of numbers or a file name",
}


def check_value(option: Option, value, where: str):
    """``value`` for ``option``, checked for its type (an int is a float too); None only where
    the default is None. Raises lidarnn.Error naming ``where`` and the option."""
    kind = option.type
    if value is None and option.default is None:
        return None
    ok = {
        "bool": isinstance(value, bool),
        "int": isinstance(value, int) and not isinstance(value, bool),
        "float": isinstance(value, (int, float)) and not isinstance(value, bool),
        "str": isinstance(value, str),
        "list": isinstance(value, str)
        or (
            isinstance(value, (list, tuple))
            and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in value)
        ),
    }[kind]
    if kind == "float" and ok and math.isnan(value):
        ok = False
    if not ok:
        raise _core.Error(f"{where}: {option.name} must be {_WANT[kind]}, got {value!r}")
    if kind == "float":
        return float(value)
    if kind == "list" and not isinstance(value, str):
        return [float(x) for x in value]
    return value


def _to_dict(self) -> dict:
    return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}


def _changed(self) -> dict:
    return {
        f.name: getattr(self, f.name)
        for f in dataclasses.fields(self)
        if getattr(self, f.name) != f.default
    }


def _make(name: str, section: str, doc: str):
    fields = []
    for o in TABLES[section]:
        kind = _PY_TYPES[o.type]
        annotation = Optional[kind] if o.default is None else kind
        if o.type == "list":
            annotation = Optional[list | str]
        meta = {"doc": o.doc, "type": o.type}
        fields.append((o.name, annotation, dataclasses.field(default=o.default, metadata=meta)))
    namespace = {
        "__doc__": doc,
        "section": section,
        "to_dict": _to_dict,
        "changed": _changed,
    }
    cls = dataclasses.make_dataclass(name, fields, namespace=namespace)
    cls.__module__ = __name__
    return cls


ReaderConfig = _make(
    "ReaderConfig",
    "reader",
    "Options of ``lidarnn.open`` for packet sources (``to_dict()``: all, ``changed()``: those "
    "not at their default); fields from ``TABLES['reader']``.",
)
OdometryConfig = _make(
    "OdometryConfig",
    "odometry",
    "Options of ``lidarnn.Odometry`` (``Odometry(**cfg.to_dict())``); fields from "
    "``TABLES['odometry']``.",
)
SequenceConfig = _make(
    "SequenceConfig",
    "sequence",
    "Options of point-cloud sequence sources only (the reader's split_deg and topic apply to "
    "them too); fields from ``TABLES['sequence']``.",
)
_CLASSES = {"reader": ReaderConfig, "odometry": OdometryConfig, "sequence": SequenceConfig}


@dataclasses.dataclass
class RunConfig:
    """A run's options, one section per stage; ``given`` holds ``section.name`` of each option
    a file set (not compared)."""

    reader: ReaderConfig = dataclasses.field(default_factory=ReaderConfig)
    odometry: OdometryConfig = dataclasses.field(default_factory=OdometryConfig)
    sequence: SequenceConfig = dataclasses.field(default_factory=SequenceConfig)
    given: frozenset = dataclasses.field(default=frozenset(), compare=False, repr=False)


def _section_of(name: str) -> Optional[str]:
    return next((s for s, rows in TABLES.items() if any(o.name == name for o in rows)), None)


def _unknown_key(section: str, key: str, where: str) -> _core.Error:
    names = [o.name for o in TABLES[section]]
    other = _section_of(key)
    if other is not None:
        hint = f"; it belongs in section {other}:"
    else:
        close = difflib.get_close_matches(key, names, n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
    return _core.Error(f"{where}: unknown {section} option {key!r}{hint}")


def update(section_config, values: dict, where: str):
    """A copy of a section's dataclass with ``values`` (name -> value) checked and set; a
    deprecated name is moved to its new one with a DeprecationWarning."""
    section = section_config.section
    by_name = {o.name: o for o in TABLES[section]}
    out = {}
    for key, value in values.items():
        new = RENAMED[section].get(key)
        if new is not None:
            warn_renamed(key, new, where)
            if new in values:
                raise _core.Error(f"{where}: {key!r} and {new!r} are the same option; give {new!r}")
            key = new
        if key not in by_name:
            raise _unknown_key(section, key, where)
        out[key] = check_value(by_name[key], value, f"{where}: {section}")
    return dataclasses.replace(section_config, **out)


def from_dict(data, where: str = "config") -> RunConfig:
    """A RunConfig from a mapping of sections (what ``load`` reads), checked."""
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise _core.Error(f"{where}: a mapping of sections ({', '.join(TABLES)}) expected")
    sections, given = {}, set()
    for section, values in data.items():
        if section not in TABLES:
            raise _core.Error(f"{where}: unknown section {section!r}; known: {', '.join(TABLES)}")
        if values is None:
            values = {}
        if not isinstance(values, dict):
            raise _core.Error(f"{where}: section {section}: a mapping of options expected")
        sections[section] = update(_CLASSES[section](), dict(values), where)
        given |= {f"{section}.{RENAMED[section].get(k, k)}" for k in values}
    return RunConfig(**sections, given=frozenset(given))


def load(path: str | os.PathLike) -> RunConfig:
    """The RunConfig of a YAML file; an unknown section or key, or a value of the wrong type,
    is a lidarnn.Error naming the file and the key (OSError if it cannot be read)."""
    return load_text(Path(path).read_text(), os.fspath(path))


def load_text(text: str, where: str = "config") -> RunConfig:
    """The RunConfig of YAML text (``where`` names it in errors)."""
    from ruamel.yaml import YAML, YAMLError

    try:
        data = YAML(typ="safe", pure=True).load(text)
    except YAMLError as e:
        raise _core.Error(f"{where}: not a YAML file: {e}".replace("\n", " ")) from None
    return from_dict(data, where)


def _null_representer():
    """ruamel's round-trip representer writing None as ``null`` (not an empty value), as a
    subclass: the library's own class stays as it is."""
    from ruamel.yaml.representer import RoundTripRepresenter

    class NullRepresenter(RoundTripRepresenter):
        pass

    NullRepresenter.add_representer(
        type(None), lambda r, _: r.represent_scalar("tag:yaml.org,2002:null", "null")
    )
    return NullRepresenter


def dump(config: RunConfig) -> str:
    """``config`` as YAML, every option of every section with its doc as a comment (what
    ``load`` reads back to an equal RunConfig)."""
    import io as _io

    from ruamel.yaml import YAML
    from ruamel.yaml.comments import CommentedMap

    top = CommentedMap()
    for section in TABLES:
        values = getattr(config, section)
        m = CommentedMap()
        for o in TABLES[section]:
            m[o.name] = getattr(values, o.name)
            m.yaml_add_eol_comment(o.doc, o.name)
        top[section] = m
    top.yaml_set_start_comment("lidarnn run config (docs/config.md); load with --config FILE")
    yaml = YAML()
    yaml.width = 4096
    yaml.Representer = _null_representer()
    out = _io.StringIO()
    yaml.dump(top, out)
    return out.getvalue()
