"""Node declaration: a decorator over a plain function (or a live-node class) and the registry.

A node type is read off the function's signature, in the spirit of Hamilton and Dagster:
positional-or-keyword arguments are input ports, keyword-only arguments are parameters,
the return annotation declares the outputs. See docs/writing_nodes.md.
"""
from __future__ import annotations

import ast
import atexit
import difflib
import hashlib
import importlib
import inspect
import json
import os
import sys
import types as _pytypes
import typing
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path

from . import types as T

__all__ = ["node", "Param", "InputFile", "InputDir", "OutputFile", "NodeType", "PortSpec", "ParamSpec",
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
class InputDir(InputFile):
    """A folder the node reads: an :class:`InputFile` whose cache key covers the relative name
    and content of every regular file under it, so an edited, added, renamed or removed file
    reruns the node (and, through the key, everything downstream)."""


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
        # a folder shares a file's machinery (FileDigests hashes a folder's names and contents)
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

    @property
    def is_dir(self) -> bool:
        """A folder to read (:class:`InputDir`) rather than a file."""
        return isinstance(self.meta, InputDir)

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
    _writes_files: bool | None = None

    @property
    def summary(self) -> str:
        return (self.doc.strip().splitlines() or [""])[0]

    @property
    def code_digest(self) -> str:
        """Hash of the code the node runs, so editing it invalidates cache entries (a common
        complaint about DVC and Snakemake): the module defining the node and the kagura modules
        it imports, transitively (see :func:`source_closure`), each as its syntax tree without
        docstrings, so comments, docstrings and blank lines never change it. The engine itself
        (kagura.runner) is not part of it. Computed once per process: the code that runs is the
        code imported, whatever happens to the files afterwards."""
        if self._code_digest is None:
            self._code_digest = _closure_digest(getattr(self.func, "__module__", ""))
        return self._code_digest

    @property
    def writes_files(self) -> bool:
        """Whether an output port holds files (a File or a list of them): such a node is a
        cache hit only while the files it wrote are intact. Decided once per type."""
        if self._writes_files is None:
            self._writes_files = any(isinstance(s.item_type, type) and issubclass(s.item_type, T.File)
                                     for s in self.outputs.values())
        return self._writes_files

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


# --------------------------------------------------------------------------- code keys
# The engine is left out of every key: a fix in the scheduler or the CLI must not throw away a
# studio's cached solves. The exceptions are engine modules whose *results* flow into node
# outputs: the YAML-with-line-numbers reader turns a user's file into the data a node computes
# on (marker pairs, controller mappings, regions), so a change there may change what nodes return.
# A module listed here that does not exist is skipped.
CODE_KEY_MODULES = ("kagura.runner.yamlines",)
_ENGINE = "kagura.runner"


@dataclass(frozen=True)
class _ParsedModule:
    digest: str       # of the AST dump without docstrings and positions
    imports: tuple    # ((level, module or "", (name, ...)), ...) as written, every import statement
    is_package: bool


_PARSED: dict[tuple, _ParsedModule] = {}           # (path, size, mtime_ns) -> parsed


class _ParsedMemo:
    """Parsed modules remembered across processes, in one small JSON file beside (not inside) the
    node cache: dumping the ASTs of the 5,000-7,000 lines a domain's key covers costs 0.1-1 s, paid
    again by every ``kagura`` process otherwise. Keyed by (path, size, mtime_ns) and the Python
    version (AST dumps differ between versions). ``KAGURA_CODE_MEMO`` names the file; ``off``
    (or an unwritable place) keeps the memo in the process only."""

    def __init__(self):
        self.entries: dict[str, list] | None = None
        self.dirty = False

    @staticmethod
    def path() -> Path | None:
        where = os.environ.get("KAGURA_CODE_MEMO", "")
        if where == "off":
            return None
        if where:
            return Path(where)
        import platformdirs

        return Path(platformdirs.user_cache_dir("kagura-code")) / f"parsed-py{sys.version_info[0]}{sys.version_info[1]}.json"

    def _load(self) -> dict:
        if self.entries is None:
            self.entries = {}
            p = self.path()
            try:
                data = json.loads(p.read_text()) if p is not None and p.is_file() else {}
                if isinstance(data, dict) and data.get("python") == sys.version:
                    self.entries = dict(data.get("modules", {}))
            except (OSError, ValueError):
                pass
        return self.entries

    def get(self, sig: tuple) -> _ParsedModule | None:
        e = self._load().get("\0".join(map(str, sig)))
        if not (isinstance(e, list) and len(e) == 3):
            return None
        digest, imports, is_package = e
        return _ParsedModule(digest=digest, imports=tuple((lv, m, tuple(ns)) for lv, m, ns in imports),
                             is_package=bool(is_package))

    def put(self, sig: tuple, parsed: _ParsedModule) -> None:
        self._load()["\0".join(map(str, sig))] = [parsed.digest, [list(i) for i in parsed.imports], parsed.is_package]
        if not self.dirty:
            self.dirty = True
            atexit.register(self.save)

    def save(self) -> None:
        p = self.path()
        if p is None or not self.dirty:
            return
        try:
            p.parent.mkdir(parents=True, exist_ok=True)
            # entries of files that no longer exist (or changed) are dropped
            live = {k: v for k, v in self.entries.items() if _still_there(k)}
            tmp = p.with_name(f"{p.name}.{os.getpid()}.tmp")
            tmp.write_text(json.dumps({"python": sys.version, "modules": live}))
            os.replace(tmp, p)
            self.dirty = False
        except OSError:
            pass


def _still_there(key: str) -> bool:
    path, size, mtime = key.split("\0")
    try:
        st = os.stat(path)
    except OSError:
        return False
    return str(st.st_size) == size and str(st.st_mtime_ns) == mtime


_MEMO = _ParsedMemo()
_CLOSURES: dict[str, str] = {}                    # node module -> digest, for this process's life


def _is_string_statement(stmt) -> bool:
    return isinstance(stmt, ast.Expr) and isinstance(stmt.value, ast.Constant) and isinstance(stmt.value.value, str)


def _parse_module(path: Path) -> _ParsedModule | None:
    """The code digest and the import statements of one source file, memoised on
    (path, size, mtime_ns); None when it cannot be read."""
    try:
        st = path.stat()
        sig = (str(path), st.st_size, st.st_mtime_ns)
        if sig in _PARSED:
            return _PARSED[sig]
        remembered = _MEMO.get(sig)
        if remembered is not None:
            _PARSED[sig] = remembered
            return remembered
        raw = path.read_bytes()
    except OSError:
        return None
    try:
        tree = ast.parse(raw, filename=str(path))
    except (SyntaxError, ValueError):
        # a module that does not parse fails when its node imports it; its bytes still key it
        parsed = _ParsedModule(digest=hashlib.blake2b(raw, digest_size=16).hexdigest(), imports=(),
                               is_package=path.name == "__init__.py")
    else:
        imports = []
        for n in ast.walk(tree):
            if isinstance(n, ast.Import):
                imports += [(0, a.name, ()) for a in n.names]
            elif isinstance(n, ast.ImportFrom):
                imports.append((n.level, n.module or "", tuple(a.name for a in n.names)))
            # A bare string statement (docstring or not) does nothing; dropping them all makes a
            # docstring edit and a comment edit equally invisible to the key.
            for fname in ("body", "orelse", "finalbody"):
                stmts = getattr(n, fname, None)
                if isinstance(stmts, list):
                    setattr(n, fname, [s for s in stmts if not _is_string_statement(s)])
        # without line/column attributes, so moving code down by a blank line changes nothing
        dump = ast.dump(tree, include_attributes=False)
        parsed = _ParsedModule(digest=hashlib.blake2b(dump.encode(), digest_size=16).hexdigest(),
                               imports=tuple(imports), is_package=path.name == "__init__.py")
    _PARSED[sig] = parsed
    _MEMO.put(sig, parsed)
    return parsed


def _locate(name: str, memo: dict) -> tuple[Path | None, list | None] | None:
    """(source file, submodule folders) of dotted module `name`, or None when there is none.

    Never imports: a module already imported is taken from sys.modules (its file is the code that
    runs), any other is asked of the import system's finders with its parent's folders, as
    importlib would, so an editable install's folder mapping is honoured without running a
    package's ``__init__``."""
    if name in memo:
        return memo[name]
    memo[name] = None
    mod = sys.modules.get(name)
    if mod is not None:
        file = getattr(mod, "__file__", None)
        search = list(getattr(mod, "__path__", None) or []) or None
        found = (Path(file) if file and file.endswith(".py") else None, search)
    else:
        parent, _, _ = name.rpartition(".")
        path = None
        if parent:
            ploc = _locate(parent, memo)
            if ploc is None or not ploc[1]:
                return None
            path = ploc[1]
        spec = None
        for finder in sys.meta_path:
            find = getattr(finder, "find_spec", None)
            try:
                spec = find(name, path) if find else None
            except (ImportError, ValueError, TypeError):
                spec = None
            if spec is not None:
                break
        if spec is None:
            return None
        origin = spec.origin if spec.has_location else None
        found = (Path(origin) if origin and origin.endswith(".py") else None,
                 list(spec.submodule_search_locations or []) or None)
    memo[name] = found
    return found


def _followed(name: str, tops: tuple) -> bool:
    if name in CODE_KEY_MODULES:
        return True
    return name.split(".")[0] in tops and not (name == _ENGINE or name.startswith(_ENGINE + "."))


def _has_source(name: str, memo: dict) -> bool:
    loc = _locate(name, memo)
    return loc is not None and loc[0] is not None


def _import_targets(name: str, parsed: _ParsedModule, tops: tuple, memo: dict) -> set[str]:
    """The modules module `name` imports anywhere in its body (function-level imports too):
    ``import a.b`` is ``a.b``; ``from a import b`` is ``a.b`` when that is a submodule, else the
    package ``a`` (its ``__init__``); relative imports are resolved against `name`'s package.
    Only modules of the distributions in `tops` count, the engine excepted."""
    package = name if parsed.is_package else name.rpartition(".")[0]
    found = set()
    for level, module, names in parsed.imports:
        if level:
            base = package.split(".")
            base = base[: len(base) - (level - 1)] if level > 1 else base
            module = ".".join(base + ([module] if module else []))
        if module.split(".")[0] not in tops:
            continue
        targets = {f"{module}.{n}" if n != "*" and _has_source(f"{module}.{n}", memo) else module
                   for n in names} if names else {module}
        found.update(t for t in targets if _followed(t, tops) and _has_source(t, memo))
    return found


def _module_closure(module: str) -> dict[str, Path]:
    """{dotted name: source file} of `module` and, transitively, of the modules it imports
    (see :func:`_import_targets`), within its own distribution and kagura's."""
    tops = tuple(dict.fromkeys((module.split(".")[0], "kagura")))
    memo: dict = {}
    files: dict[str, Path] = {}
    todo = [module]
    while todo:
        name = todo.pop()
        if name in files or not _has_source(name, memo):
            continue
        files[name] = _locate(name, memo)[0]
        parsed = _parse_module(files[name])
        if parsed is not None:
            todo += sorted(_import_targets(name, parsed, tops, memo) - files.keys())
    return dict(sorted(files.items()))


def source_closure(module: str) -> list[Path]:
    """Source files a node's code key covers: its module (dotted name, e.g.
    ``kagura.nodes.mesh.nodes``) and the kagura modules it imports, transitively, at module
    granularity and function-level imports included, the engine kagura.runner excepted (bar
    :data:`CODE_KEY_MODULES`). Found by reading the source (ast), never by importing."""
    return sorted(_module_closure(module).values())


def _closure_digest(module: str) -> str:
    if module not in _CLOSURES:
        h = hashlib.blake2b(digest_size=12)
        for name, path in _module_closure(module).items():
            parsed = _parse_module(path)
            # a module's dotted name, not its path: the key is the same in every checkout and
            # on every farm worker
            h.update(f"{name}\0{parsed.digest if parsed else 'unreadable'}\n".encode())
        _CLOSURES[module] = h.hexdigest()
    return _CLOSURES[module]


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
        # each parameter with the hints of its own function: a live node's tick may take an
        # input of the same name as an __init__ parameter, and one must not retype the other
        params_ = []
        for target in targets:
            target_hints = typing.get_type_hints(target, include_extras=True)
            skip = {"self", "t", "events"} if live else set()
            params_ += [(p, target_hints) for p in inspect.signature(target).parameters.values() if p.name not in skip]
        hints = target_hints   # the return annotation: the function's, or a live node's tick's
        inputs, params = {}, {}
        for p, hints_of_p in params_:
            if p.kind in (p.VAR_KEYWORD, p.VAR_POSITIONAL) and live:
                continue
            if p.kind is p.KEYWORD_ONLY:
                tp, meta = _unwrap(hints_of_p.get(p.name, typing.Any))
                params[p.name] = ParamSpec(p.name, tp, p.default, meta)
            elif p.kind in (p.POSITIONAL_OR_KEYWORD, p.POSITIONAL_ONLY):
                tp, optional = _strip_optional(_unwrap(hints_of_p[p.name])[0])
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
    loaded = []
    for ep in sorted(metadata.entry_points(group=ENTRY_POINT_GROUP), key=lambda e: e.name):
        try:
            loaded.append(ep.load())
        except Exception as e:  # a broken package must not take the whole registry down
            problems.append(f"entry point {ep.name} ({ep.value}): {type(e).__name__}: {e}")
    # KAGURA_PLUGINS=mod1,mod2 loads node modules without packaging them (studio scripts, tests)
    for modname in filter(None, (m.strip() for m in os.environ.get("KAGURA_PLUGINS", "").split(","))):
        try:
            loaded.append(importlib.import_module(modname))
        except Exception as e:
            problems.append(f"KAGURA_PLUGINS module {modname}: {type(e).__name__}: {e}")
    _load_builtin_and_plugins.problems = problems
    _load_builtin_and_plugins.modules = loaded
    return problems


def preload_for_threads() -> list[str]:
    """Import every module a node module names in its ``PRELOAD`` tuple, once, on the calling
    thread; executors call it before they start the threads that run nodes. Returns problems
    (also added to :func:`load_problems`).

    Not at registry load: pxr alone costs about 0.4 s, which every command that runs nothing
    (``kagura nodes``, ``validate``, ``inspect``, ``cache``) would pay.
    """
    global _PRELOADED
    _load_builtin_and_plugins()
    if _PRELOADED:
        return []
    _PRELOADED = True
    problems = _preload(getattr(_load_builtin_and_plugins, "modules", []))
    _load_builtin_and_plugins.problems = load_problems() + problems
    return problems


_PRELOADED = False


def _preload(modules) -> list[str]:
    """Import the ``PRELOAD`` modules of `modules` here, on the thread that calls it (the main
    one, before any executor starts its threads).

    Some extension modules must not initialise while another thread imports an extension: USD's
    ``pxr`` deadlocks a concurrent first import of scipy in about half of the tries (both threads
    wait in the dynamic loader), which hung a ``-j 2`` run. Nodes import such libraries lazily,
    on executor threads, so their domains list them here once instead.
    """
    problems = []
    for mod in modules:
        for name in getattr(mod, "PRELOAD", ()):
            try:
                importlib.import_module(name)
            except Exception as e:
                problems.append(f"{getattr(mod, '__name__', mod)}: PRELOAD {name}: {type(e).__name__}: {e}")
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
