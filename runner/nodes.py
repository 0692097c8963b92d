"""Node declaration: a decorator over a plain function (or a live-node class) and the registry.

A node type is read off the function's signature, in the spirit of Hamilton and Dagster:
positional-or-keyword arguments are input ports, keyword-only arguments are parameters,
the return annotation declares the outputs. See docs/writing_nodes.md.
"""
from __future__ import annotations

import difflib
import hashlib
import importlib
import importlib.util
import inspect
import os
import sys
import types as _pytypes
import typing
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path

from . import types as T

__all__ = ["node", "Param", "InputFile", "OutputFile", "NodeType", "PortSpec", "ParamSpec",
           "registry", "get_node_type", "all_node_types", "closest_names", "ENTRY_POINT_GROUP"]

ENTRY_POINT_GROUP = "kagura.nodes"
_MISSING = inspect.Parameter.empty


@dataclass(frozen=True)
class Param:
    """Documentation and bounds of a node parameter: ``Annotated[float, Param("doc", ge=0)]``."""

    doc: str = ""
    ge: float | None = None
    gt: float | None = None
    le: float | None = None
    lt: float | None = None
    choices: tuple | None = None


@dataclass(frozen=True)
class InputFile(Param):
    """A path the node reads: resolved against the working directory, must exist at validation,
    and its content (not its name or mtime) goes into the cache key."""


@dataclass(frozen=True)
class OutputFile(Param):
    """A path the node writes: resolved under the run's output folder."""


@dataclass(frozen=True)
class PortSpec:
    name: str
    type: object
    optional: bool = False

    @property
    def is_list(self) -> bool:
        return typing.get_origin(self.type) is list

    @property
    def item_type(self):
        return typing.get_args(self.type)[0] if self.is_list else self.type

    @property
    def type_name(self) -> str:
        return T.type_name(self.type)


@dataclass(frozen=True)
class ParamSpec:
    name: str
    type: object
    default: object = _MISSING
    meta: Param = field(default_factory=Param)

    @property
    def required(self) -> bool:
        return self.default is _MISSING

    @property
    def kind(self) -> str:
        if isinstance(self.meta, InputFile):
            return "input_file"
        if isinstance(self.meta, OutputFile):
            return "output_file"
        return "value"

    def check(self, value) -> str | None:
        """Why `value` is not acceptable for this parameter (None when it is)."""
        why = _check_param_type(value, self.type)
        if why:
            return why
        m = self.meta
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            for bound, ok, sym in ((m.ge, lambda b: value >= b, ">="), (m.gt, lambda b: value > b, ">"),
                                   (m.le, lambda b: value <= b, "<="), (m.lt, lambda b: value < b, "<")):
                if bound is not None and not ok(bound):
                    return f"must be {sym} {bound}, got {value}"
        if m.choices is not None and value not in m.choices:
            return f"must be one of {list(m.choices)}, got {value!r}"
        return None

    def type_text(self) -> str:
        return _type_text(self.type)


def _type_text(tp) -> str:
    origin = typing.get_origin(tp)
    if origin is typing.Literal:
        return " | ".join(repr(a) for a in typing.get_args(tp))
    if origin in (typing.Union, _pytypes.UnionType):
        return " | ".join(_type_text(a) for a in typing.get_args(tp))
    if origin is not None:
        args = ", ".join(_type_text(a) for a in typing.get_args(tp))
        return f"{getattr(origin, '__name__', str(origin))}[{args}]"
    return "None" if tp is type(None) else getattr(tp, "__name__", str(tp))


def _check_param_type(value, tp) -> str | None:
    origin = typing.get_origin(tp)
    if tp is typing.Any:
        return None
    if origin is typing.Literal:
        choices = typing.get_args(tp)
        return None if value in choices else f"must be one of {list(choices)}, got {value!r}"
    if origin in (typing.Union, _pytypes.UnionType):
        reasons = [_check_param_type(value, a) for a in typing.get_args(tp)]
        return None if any(r is None for r in reasons) else f"expected {_type_text(tp)}, got {value!r}"
    if tp is type(None):
        return None if value is None else f"expected None, got {value!r}"
    if origin in (list, tuple):
        if not isinstance(value, (list, tuple)):
            return f"expected a list, got {type(value).__name__} {value!r}"
        args = typing.get_args(tp)
        if args and args[-1] is not Ellipsis:
            for i, v in enumerate(value):
                if (why := _check_param_type(v, args[0] if origin is list else args[min(i, len(args) - 1)])):
                    return f"item {i}: {why}"
        return None
    if origin is dict or tp is dict:
        return None if isinstance(value, dict) else f"expected a mapping, got {type(value).__name__}"
    if tp is bool:
        return None if isinstance(value, bool) else f"expected true or false, got {value!r}"
    if tp is int:
        return None if isinstance(value, int) and not isinstance(value, bool) else f"expected an integer, got {value!r}"
    if tp is float:
        return None if isinstance(value, (int, float)) and not isinstance(value, bool) else f"expected a number, got {value!r}"
    if tp is str:
        return None if isinstance(value, str) else f"expected a string, got {type(value).__name__} {value!r}"
    return None


@dataclass
class NodeType:
    """A declared node type."""

    name: str
    version: int
    func: object
    inputs: dict
    outputs: dict
    params: dict
    doc: str
    multi_output: type | None = None
    live: bool = False
    cache: bool = True
    _code_digest: str | None = None

    @property
    def summary(self) -> str:
        return (self.doc.strip().splitlines() or [""])[0]

    @property
    def code_digest(self) -> str:
        """Hash of the source the node depends on, so editing it invalidates cache entries
        (a common complaint about DVC and Snakemake): every module of the node's package and
        of the packages those modules import, function-level imports included (see
        :func:`source_closure`). The engine itself (kagura.runner) is not part of it."""
        if self._code_digest is None:
            module = getattr(self.func, "__module__", "")
            self._code_digest = _closure_digest(module if _is_package(module) else module.rpartition(".")[0] or module)
        return self._code_digest

    def call(self, inputs: dict, params: dict) -> dict:
        """Run the node on concrete inputs and params; returns {output port: value}."""
        if self.live:
            raise TypeError(f"{self.name} is a live node: run it with `kagura live`")
        return self.as_outputs(self.func(**inputs, **params))

    def as_outputs(self, result) -> dict:
        """A node's return value (a function's, a live node's tick or close) as {port: value}."""
        if not self.outputs:
            return {}
        if self.multi_output is None:
            (port,) = self.outputs
            return {port: result}
        if isinstance(result, dict):
            missing = [k for k in self.outputs if k not in result]
            if missing:
                raise TypeError(f"returned a dict without output port(s) {', '.join(missing)}")
            return {k: result[k] for k in self.outputs}
        return {k: getattr(result, k) for k in self.outputs}


def _unwrap(annotation):
    """(type, Param meta) from a possibly Annotated annotation."""
    if typing.get_origin(annotation) is typing.Annotated:
        tp, *extra = typing.get_args(annotation)
        meta = next((e for e in extra if isinstance(e, Param)), Param())
        return tp, meta
    return annotation, Param()


def _strip_optional(tp):
    if typing.get_origin(tp) in (typing.Union, _pytypes.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(args) == 1:
            return args[0], True
    return tp, False


def _is_package(modname: str) -> bool:
    mod = sys.modules.get(modname)
    return bool(mod is not None and hasattr(mod, "__path__"))


def _package_dirs(name: str) -> tuple[str, list[Path]] | None:
    """The longest package prefix of dotted `name` and its folders. Only packages are ever
    imported on the way (importing a module to find it would run its top-level code, e.g. a
    test's conftest)."""
    parts = name.split(".")
    top = sys.modules.get(parts[0])
    if top is None or not hasattr(top, "__path__"):
        return None
    dirs = [Path(p) for p in top.__path__]
    found = (parts[0], dirs)
    for i, part in enumerate(parts[1:], start=2):
        prefix = ".".join(parts[:i])
        mod = sys.modules.get(prefix)
        if mod is not None:
            sub = [Path(p) for p in getattr(mod, "__path__", [])]
        else:
            # find_spec imports only the parent, a package already known: never a leaf module.
            # (It honours editable installs' folder mappings, which a plain walk would miss.)
            try:
                spec = importlib.util.find_spec(prefix)
            except (ImportError, ValueError):
                spec = None
            sub = [Path(p) for p in (spec.submodule_search_locations or [])] if spec else []
        if not sub:
            break
        dirs = sub
        found = (".".join(parts[:i]), dirs)
    return found


def _imported_packages(path: Path, package: str) -> set[str]:
    """Dotted names a module imports anywhere in its body (relative imports resolved)."""
    import ast

    try:
        tree = ast.parse(path.read_text())
    except (OSError, SyntaxError, ValueError):
        return set()
    found = set()
    for n in ast.walk(tree):
        if isinstance(n, ast.Import):
            found.update(a.name for a in n.names)
        elif isinstance(n, ast.ImportFrom):
            if n.level:
                base = package.split(".")
                base = base[: len(base) - (n.level - 1)] if n.level > 1 else base
                target = ".".join(base + ([n.module] if n.module else []))
            else:
                target = n.module or ""
            found.add(target)
            found.update(f"{target}.{a.name}" for a in n.names)
    return found


_CLOSURES: dict[str, str] = {}


def source_closure(package: str) -> list[Path]:
    """Source files of `package` and, transitively, of the packages of the same top-level
    distribution that they import anywhere (``kagura.nodes.face`` pulls in
    ``kagura.nodes.audio`` and ``kagura.nodes.motion``), excluding the engine ``kagura.runner``.
    Found by reading the source (ast), never by importing."""
    top = package.split(".")[0]
    seen, todo, files = set(), [package], []
    while todo:
        pkg = todo.pop()
        if pkg in seen or pkg.startswith("kagura.runner"):
            continue
        seen.add(pkg)
        located = _package_dirs(pkg)
        if located is None or located[0] != pkg:
            continue
        pfiles = sorted(f for d in located[1] for f in d.glob("*.py"))
        files += pfiles
        for f in pfiles:
            for name in _imported_packages(f, pkg):
                if name.split(".")[0] != top or name.startswith("kagura.runner"):
                    continue
                hit = _package_dirs(name)
                if hit is not None and hit[0] not in seen:
                    todo.append(hit[0])
    return sorted(set(files))


def _closure_digest(package: str) -> str:
    if package not in _CLOSURES:
        h = hashlib.blake2b(digest_size=12)
        for f in source_closure(package):
            h.update(f"{f.name}\0".encode())
            h.update(f.read_bytes())
        _CLOSURES[package] = h.hexdigest()
    return _CLOSURES[package]


_REGISTRY: dict[str, NodeType] = {}
_LOADED = False


def node(name: str, *, version: int = 1, output: str | None = None, cache: bool = True):
    """Declare a node type over a function (batch node) or a class with ``tick`` (live node).

    Parameters
    ----------
    name : str
        Dotted node type name, ``domain.verb_object`` (``mesh.deformation_transfer``).
    version : int
        Bump when the node's behaviour changes in a way its module source does not show.
    output : str, optional
        Name of the single output port (default: the output type's name in snake case).
    cache : bool
        False for nodes cheaper to rerun than to store.
    """

    def decorate(obj):
        live = inspect.isclass(obj)
        if live and not hasattr(obj, "tick"):
            raise TypeError(f"{name}: a live node class needs a tick(self, t, events, **inputs) method")
        # a live node: parameters from __init__, input ports from tick (after t and events)
        targets = [obj.__init__, obj.tick] if live else [obj]
        hints = {}
        params_ = []
        for target in targets:
            hints.update(typing.get_type_hints(target, include_extras=True))
            skip = {"self", "t", "events"} if live else set()
            params_ += [p for p in inspect.signature(target).parameters.values() if p.name not in skip]
        inputs, params = {}, {}
        for p in params_:
            if p.kind in (p.VAR_KEYWORD, p.VAR_POSITIONAL) and live:
                continue
            if p.kind is p.KEYWORD_ONLY:
                tp, meta = _unwrap(hints.get(p.name, typing.Any))
                params[p.name] = ParamSpec(p.name, tp, p.default, meta)
            elif p.kind in (p.POSITIONAL_OR_KEYWORD, p.POSITIONAL_ONLY):
                tp, optional = _strip_optional(_unwrap(hints[p.name])[0])
                optional = optional or p.default is None
                item = typing.get_args(tp)[0] if typing.get_origin(tp) is list else tp
                if not T.is_port_type(item):
                    raise TypeError(f"{name}: input {p.name!r} has type {T.type_name(tp)}, which is not a port type")
                inputs[p.name] = PortSpec(p.name, tp, optional)
            else:
                raise TypeError(f"{name}: *args/**kwargs are not supported in node signatures")
        ret = hints.get("return")
        multi = None
        outputs = {}
        if ret is not None and isinstance(ret, type) and issubclass(ret, tuple) and hasattr(ret, "_fields"):
            multi = ret
            for fname, ftp in typing.get_type_hints(ret).items():
                outputs[fname] = PortSpec(fname, ftp)
        elif ret is not None and ret is not type(None):
            outputs[output or T.port_name_for(ret)] = PortSpec(output or T.port_name_for(ret), ret)
        for spec in outputs.values():
            item = spec.item_type
            if not T.is_port_type(item):
                raise TypeError(f"{name}: output {spec.name!r} has type {spec.type_name}, which is not a port type")
        nt = NodeType(name=name, version=version, func=obj, inputs=inputs, outputs=outputs, params=params,
                      doc=inspect.getdoc(obj) or "", multi_output=multi, live=live, cache=cache)
        prev = _REGISTRY.get(name)
        if prev is not None and prev.func.__qualname__ != obj.__qualname__:
            raise TypeError(f"node type {name!r} is declared twice: {prev.func.__module__} and {obj.__module__}")
        _REGISTRY[name] = nt
        obj.__kagura_node__ = nt
        return obj

    return decorate


def _load_builtin_and_plugins() -> list[str]:
    """Import every node module registered in the `kagura.nodes` entry-point group (kagura's own
    domains are registered there by its pyproject.toml, like any third-party package, so the
    engine names no domain) and those of ``KAGURA_PLUGINS``; returns load problems."""
    global _LOADED
    problems = []
    if _LOADED:
        return problems
    _LOADED = True
    for ep in sorted(metadata.entry_points(group=ENTRY_POINT_GROUP), key=lambda e: e.name):
        try:
            ep.load()
        except Exception as e:  # a broken package must not take the whole registry down
            problems.append(f"entry point {ep.name} ({ep.value}): {type(e).__name__}: {e}")
    # KAGURA_PLUGINS=mod1,mod2 loads node modules without packaging them (studio scripts, tests)
    for modname in filter(None, (m.strip() for m in os.environ.get("KAGURA_PLUGINS", "").split(","))):
        try:
            importlib.import_module(modname)
        except Exception as e:
            problems.append(f"KAGURA_PLUGINS module {modname}: {type(e).__name__}: {e}")
    _load_builtin_and_plugins.problems = problems
    return problems


def registry() -> dict[str, NodeType]:
    """All node types: built-in domains and third-party packages of the `kagura.nodes` group."""
    _load_builtin_and_plugins()
    return _REGISTRY


def load_problems() -> list[str]:
    registry()
    return getattr(_load_builtin_and_plugins, "problems", [])


def get_node_type(name: str) -> NodeType | None:
    return registry().get(name)


def all_node_types() -> list[NodeType]:
    return sorted(registry().values(), key=lambda n: n.name)


def closest_names(name: str, n: int = 3) -> list[str]:
    return difflib.get_close_matches(name, list(registry()), n=n, cutoff=0.5)
