"""Port types: the small closed set of data classes that travel along graph edges.

Every port type is a dataclass registered with :func:`port_type`. The runner knows how to
fingerprint and store any of them without code from the domain: a value is flattened into a
JSON document (metadata) plus a dict of numpy arrays (stored as ``.npz``, loaded with
``allow_pickle=False``). Nothing is ever pickled, so a cache on a shared farm disk cannot be a
way to run code.

The fingerprint hashes the same flattened form and includes each array's dtype and shape, not
just its bytes (a (2, 3) float32 array and a (3, 2) one with the same bytes differ).
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import re
import types as _pytypes
import typing
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = [
    "port_type", "PORT_TYPES", "JSON_TYPES", "type_name", "is_port_type", "encode", "decode",
    "fingerprint", "hash_file", "port_name_for",
    "Table", "File", "Stage",
]

#: name -> class of every registered port type
PORT_TYPES: dict[str, type] = {}
#: builtins that may be ports; their values must be JSON-serialisable
JSON_TYPES = (int, float, str, bool, dict, list)


def port_type(cls):
    """Register a dataclass as a port type (usable as a node input or output annotation)."""
    if not dataclasses.is_dataclass(cls):
        cls = dataclass(cls)
    name = cls.__name__
    if name in PORT_TYPES and PORT_TYPES[name] is not cls:
        prev = PORT_TYPES[name]
        raise TypeError(f"port type name {name!r} is taken by {prev.__module__}.{prev.__qualname__}")
    PORT_TYPES[name] = cls
    return cls


def is_port_type(tp) -> bool:
    return tp in JSON_TYPES or (isinstance(tp, type) and tp.__name__ in PORT_TYPES
                                and PORT_TYPES[tp.__name__] is tp)


def type_name(tp) -> str:
    """Printable name of a port annotation (``Mesh``, ``list[MotionClip]``, ``float``)."""
    origin = typing.get_origin(tp)
    if origin is list:
        (arg,) = typing.get_args(tp) or (typing.Any,)
        return f"list[{type_name(arg)}]"
    return getattr(tp, "__name__", str(tp))


def port_name_for(tp) -> str:
    """Default output port name for a single-output node: the type in snake case."""
    return re.sub(r"(?<!^)(?=[A-Z])", "_", type_name(tp)).lower().replace("[", "_").replace("]", "")


# --------------------------------------------------------------------------- flattening
def encode(value) -> tuple[object, dict[str, np.ndarray]]:
    """Flatten a port value into (JSON document, arrays)."""
    arrays: dict[str, np.ndarray] = {}

    def enc(v):
        if isinstance(v, np.ndarray):
            if v.dtype == object:
                raise TypeError("object arrays cannot be stored (they would need pickle)")
            key = f"a{len(arrays)}"
            arrays[key] = v
            return {"__array__": key}
        if dataclasses.is_dataclass(v) and not isinstance(v, type):
            return {"__type__": type(v).__name__,
                    "fields": {f.name: enc(getattr(v, f.name)) for f in dataclasses.fields(v)}}
        if isinstance(v, dict):
            if not all(isinstance(k, str) for k in v):
                raise TypeError("only dicts with string keys can be stored")
            if "__array__" in v or "__type__" in v:
                return {"__dict__": {k: enc(x) for k, x in v.items()}}
            return {k: enc(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [enc(x) for x in v]
        if isinstance(v, np.generic):
            return v.item()
        if v is None or isinstance(v, (bool, int, float, str)):
            return v
        raise TypeError(f"cannot store a value of type {type(v).__name__}")

    return enc(value), arrays


def decode(doc, arrays) -> object:
    """Inverse of :func:`encode`; `arrays` maps keys to arrays (an open NpzFile works)."""

    def dec(v):
        if isinstance(v, dict):
            if "__array__" in v and len(v) == 1:
                return np.asarray(arrays[v["__array__"]])
            if "__type__" in v:
                cls = PORT_TYPES.get(v["__type__"])
                if cls is None:
                    raise TypeError(f"unknown stored type {v['__type__']!r} (is its node package installed?)")
                return cls(**{k: dec(x) for k, x in v["fields"].items()})
            if "__dict__" in v and len(v) == 1:
                return {k: dec(x) for k, x in v["__dict__"].items()}
            return {k: dec(x) for k, x in v.items()}
        if isinstance(v, list):
            return [dec(x) for x in v]
        return v

    return dec(doc)


def fingerprint(value) -> str:
    """Content hash of a port value: structure, dtypes, shapes and bytes (blake2b, hex)."""
    doc, arrays = encode(value)
    h = hashlib.blake2b(digest_size=20)
    h.update(json.dumps(doc, sort_keys=True, separators=(",", ":")).encode())
    for key in sorted(arrays, key=lambda k: int(k[1:])):
        a = np.ascontiguousarray(arrays[key])
        h.update(f"{key}|{a.dtype.str}|{a.shape}|".encode())
        h.update(a.data if a.size else b"")
    return h.hexdigest()


def hash_file(path, chunk: int = 1 << 20) -> str:
    """blake2b of a file's content (hex)."""
    h = hashlib.blake2b(digest_size=20)
    with open(path, "rb") as f:
        while block := f.read(chunk):
            h.update(block)
    return h.hexdigest()


def check_value(value, tp) -> str | None:
    """Why `value` is not a valid value of port annotation `tp` (None when it is)."""
    origin = typing.get_origin(tp)
    if origin is list:
        (arg,) = typing.get_args(tp)
        if not isinstance(value, (list, tuple)):
            return f"expected a list of {type_name(arg)}, got {type(value).__name__}"
        for i, v in enumerate(value):
            if (why := check_value(v, arg)) is not None:
                return f"item {i}: {why}"
        return None
    if origin in (typing.Union, _pytypes.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        tp = next(a for a in args if a is not type(None))
    if tp is float and isinstance(value, (int, float)) and not isinstance(value, bool):
        return None
    if isinstance(tp, type) and isinstance(value, tp):
        return None
    return f"expected {type_name(tp)}, got {type(value).__name__}"


# --------------------------------------------------------------------------- engine types
@port_type
@dataclass(eq=False)
class Table:
    """A small result table (evaluation nodes): printed as text and written as JSON."""

    title: str
    columns: list
    rows: list
    notes: str = ""

    def __post_init__(self):
        # the JSON's records are keyed by column: two columns of one name would lose one
        seen = [c for i, c in enumerate(self.columns) if c in self.columns[:i]]
        if seen:
            raise ValueError(f"table {self.title!r}: column names must be unique, repeated: {seen}")

    def to_text(self, floatfmt: str = ".4g") -> str:
        cells = [[f"{c:{floatfmt}}" if isinstance(c, float) else str(c) for c in r] for r in self.rows]
        widths = [max(len(str(h)), *(len(r[i]) for r in cells)) if cells else len(str(h))
                  for i, h in enumerate(self.columns)]
        line = "  ".join(str(h).ljust(w) for h, w in zip(self.columns, widths))
        out = [self.title, line, "-" * len(line)]
        out += ["  ".join(c.ljust(w) for c, w in zip(r, widths)) for r in cells]
        if self.notes:
            out.append(self.notes)
        return "\n".join(out)

    def to_records(self) -> list[dict]:
        return [dict(zip(self.columns, r)) for r in self.rows]


@port_type
@dataclass(eq=False)
class File:
    """A file a node wrote (figure, JSON, BVH ...). The runner fills `digest` (blake2b of the content) after the node
    runs and reruns the node when the file is later missing or changed."""

    path: str
    digest: str = ""

    def __fspath__(self) -> str:
        return self.path

    @property
    def exists(self) -> bool:
        return Path(self.path).is_file()


@port_type
@dataclass(eq=False)
class Stage(File):
    """A USD stage written by a node (a path to a .usda/.usdc/.usdz file)."""
