"""Graph files: YAML (format version 1) to a validated, flattened graph.

Loading is safe (PyYAML's SafeLoader composes the document; no tags are constructed) and
validates everything before any node runs. Every problem is collected, each with the file and
line, the node and the port or parameter, and raised together as one GraphError.

Format::

    kagura: 1
    name: character_transfer
    description: one line
    params:                       # graph parameters, overridable with --set name=value
      target: assets/face.usda    # a plain default ...
      depth: {default: 4, doc: "region tree depth"}   # ... or with a doc
    inputs:                       # only in a graph used as a subgraph: typed entry points
      mesh: Mesh                  # inner nodes read it as `input.mesh`
    outputs:                      # graph results (and a subgraph's output ports)
      rig: ct.rig
    nodes:
      target: {type: usd.read_mesh, params: {path: "${target}"}}
      ct:     {type: mesh.character_transfer, inputs: {rig: dt.rig}, outputs: [rig]}
      face:   {graph: face_rig.yaml, params: {depth: 3}, inputs: {mesh: target.mesh}}

``${name}`` substitutes a graph parameter (a whole-string reference keeps the value's type);
``${name}`` and ``${graph_dir}`` are built in.
"""
from __future__ import annotations

import os
import re
import typing
from dataclasses import dataclass, field
from pathlib import Path

import networkx as nx
import yaml

from . import nodes as N
from . import types as T
from .errors import Diagnostic, GraphError

__all__ = ["Ref", "NodeInstance", "Graph", "load_graph", "parse_overrides", "FORMAT_VERSION"]

FORMAT_VERSION = 1
_SUBST = re.compile(r"\$\{([A-Za-z_][A-Za-z0-9_]*)\}")
_NODE_KEYS = {"type", "graph", "params", "inputs", "outputs", "doc"}
_TOP_KEYS = {"kagura", "name", "description", "params", "inputs", "outputs", "nodes"}
_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_\-]*$")


@dataclass(frozen=True)
class Ref:
    """A reference to an output port: ``node.port``."""

    node: str
    port: str

    def __str__(self) -> str:
        return f"{self.node}.{self.port}"


@dataclass(frozen=True)
class Loc:
    file: str
    line: int | None
    via: tuple = ()


@dataclass
class NodeInstance:
    """One node of a flattened graph, with resolved params and input references."""

    name: str
    type: N.NodeType
    params: dict
    inputs: dict            # port -> Ref | list[Ref]
    publish: list
    loc: Loc

    def gather_inputs(self, value_of, ports=None) -> dict:
        """``{port: value}`` with ``value_of(ref)`` for each reference (a list port gets the
        list), for all input ports or those in `ports`."""
        out = {}
        for port, ref in self.inputs.items():
            if ports is None or port in ports:
                out[port] = [value_of(r) for r in ref] if isinstance(ref, list) else value_of(ref)
        return out

    def upstream(self) -> list[str]:
        out = []
        for v in self.inputs.values():
            out += [r.node for r in (v if isinstance(v, list) else [v])]
        return out


@dataclass
class Graph:
    """A validated graph: nodes in topological order, its DAG and its declared outputs."""

    name: str
    file: str
    params: dict
    nodes: dict
    outputs: dict
    dag: nx.DiGraph
    description: str = ""

    def order(self) -> list[str]:
        return list(nx.lexicographical_topological_sort(self.dag))


# --------------------------------------------------------------------------- YAML with lines
_PLAIN_TAGS = {"tag:yaml.org,2002:map", "tag:yaml.org,2002:seq"}


class _Doc:
    """Plain Python data composed from YAML plus the line of every key path."""

    def __init__(self, file: str):
        self.file = file
        self.lines: dict[tuple, int] = {}
        self.dups: list[tuple[tuple, int, int]] = []

    def build(self, node, path=()):
        self.lines.setdefault(path, node.start_mark.line + 1)
        if isinstance(node, (yaml.MappingNode, yaml.SequenceNode)) and node.tag not in _PLAIN_TAGS:
            # mappings and sequences are built here, not by the SafeLoader: refuse tags ourselves
            raise yaml.constructor.ConstructorError(None, None, f"tag {node.tag!r} is not allowed", node.start_mark)
        if isinstance(node, yaml.MappingNode):
            out = {}
            for k, v in node.value:
                key = self.build(k, path + ("<key>",))
                key = str(key)
                if key in out:
                    self.dups.append((path + (key,), self.lines[path + (key,)], k.start_mark.line + 1))
                self.lines[path + (key,)] = k.start_mark.line + 1
                out[key] = self.build(v, path + (key,))
            return out
        if isinstance(node, yaml.SequenceNode):
            return [self.build(v, path + (i,)) for i, v in enumerate(node.value)]
        return yaml.SafeLoader.construct_object(self._loader, node, deep=True)

    def line(self, *path) -> int | None:
        while path and path not in self.lines:
            path = path[:-1]
        return self.lines.get(path)

    _loader = yaml.SafeLoader("")


def _parse_scalar(text: str):
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError:
        return text


def parse_overrides(items: list[str]) -> dict:
    """``["a=1", "b=x.usda"]`` -> ``{"a": 1, "b": "x.usda"}`` (values parsed as YAML scalars)."""
    out = {}
    for item in items:
        if "=" not in item:
            raise GraphError([Diagnostic(f"--set {item!r}: expected name=value")])
        k, v = item.split("=", 1)
        out[k.strip()] = _parse_scalar(v)
    return out


# --------------------------------------------------------------------------- loader
class _Loader:
    def __init__(self, out_dir: Path, cwd: Path):
        self.out_dir = out_dir
        self.cwd = cwd
        self.errors: list[Diagnostic] = []
        self.stack: list[str] = []

    def err(self, msg, doc: _Doc | None, path=(), node=None, port=None, via=()):
        self.errors.append(Diagnostic(msg, file=doc.file if doc else None,
                                      line=doc.line(*path) if doc else None, node=node, port=port, via=via))

    def load(self, file: Path, overrides: dict, via=(), prefix="", bindings=None):
        """Load `file`; returns (nodes dict, outputs {name: (Ref, type)}, meta) or None."""
        file = Path(file)
        shown = _display_path(file, self.cwd)
        doc = _Doc(shown)
        if str(file.resolve()) in self.stack:
            self.err("subgraph includes itself: " + " -> ".join(self.stack + [str(file.resolve())]), None, via=via)
            return None
        try:
            text = file.read_text()
        except OSError as e:
            self.err(f"cannot read graph file: {e.strerror}", doc, via=via)
            return None
        try:
            # the C composer (libyaml) where present: 10x faster on big graphs, same nodes and marks
            tree = yaml.compose(text, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))
            data = doc.build(tree) if tree is not None else None
        except yaml.YAMLError as e:
            mark = getattr(e, "problem_mark", None)
            self.errors.append(Diagnostic(f"not valid YAML: {getattr(e, 'problem', e)}", file=shown,
                                          line=mark.line + 1 if mark else None, via=via))
            return None
        if not isinstance(data, dict):
            self.err("a graph file must be a mapping with `kagura: 1` and `nodes:`", doc, via=via)
            return None
        for path, first, second in doc.dups:
            what = "node" if path[:1] == ("nodes",) and len(path) == 2 else "key"
            self.errors.append(Diagnostic(f"duplicate {what} name {path[-1]!r} (first defined on line {first})",
                                          file=shown, line=second, node=path[-1] if what == "node" else None, via=via))
        if data.get("kagura") != FORMAT_VERSION:
            self.err(f"missing or unsupported format version: expected `kagura: {FORMAT_VERSION}`, "
                     f"got {data.get('kagura')!r}", doc, ("kagura",), via=via)
        for k in data:
            if k not in _TOP_KEYS:
                self.err(f"unknown top-level key {k!r} (expected one of {sorted(_TOP_KEYS)})", doc, (k,), via=via)
        self.stack.append(str(file.resolve()))
        try:
            return self._load_body(file, doc, data, overrides, via, prefix, bindings or {})
        finally:
            self.stack.pop()

    def _graph_params(self, file, doc, data, overrides, via):
        decl = data.get("params") or {}
        if not isinstance(decl, dict):
            self.err("`params` must be a mapping of name: default", doc, ("params",), via=via)
            decl = {}
        values = {}
        for k, v in decl.items():
            values[k] = v.get("default") if isinstance(v, dict) and "default" in v else v
        for k, v in overrides.items():
            if k not in decl:
                near = ", ".join(__import__("difflib").get_close_matches(k, list(decl), 2)) or ", ".join(decl) or "none"
                self.err(f"unknown graph parameter {k!r} (graph parameters: {near})", doc, ("params",), port=k, via=via)
            values[k] = v
        values.setdefault("name", data.get("name") or file.stem)
        values.setdefault("graph_dir", str(file.resolve().parent))
        return values

    def _subst(self, value, gparams, doc, path, node, via):
        if isinstance(value, str):
            m = _SUBST.fullmatch(value)
            if m:
                if m.group(1) in gparams:
                    return self._subst(gparams[m.group(1)], gparams, doc, path, node, via)
            missing = [n for n in _SUBST.findall(value) if n not in gparams]
            for n in missing:
                self.err(f"unresolved ${{{n}}}: no graph parameter {n!r} (declare it under `params:` or pass --set {n}=...)",
                         doc, path, node=node, port=path[-1] if path else None, via=via)
            if missing:
                return value
            return _SUBST.sub(lambda mm: str(gparams[mm.group(1)]), value)
        if isinstance(value, list):
            return [self._subst(v, gparams, doc, path + (i,), node, via) for i, v in enumerate(value)]
        if isinstance(value, dict):
            return {k: self._subst(v, gparams, doc, path + (k,), node, via) for k, v in value.items()}
        return value

    def _load_body(self, file, doc, data, overrides, via, prefix, bindings):
        gparams = self._graph_params(file, doc, data, overrides, via)
        raw_nodes = data.get("nodes")
        if not isinstance(raw_nodes, dict) or not raw_nodes:
            self.err("`nodes` must be a non-empty mapping of node name: {type: ..., ...}", doc, ("nodes",), via=via)
            raw_nodes = {}
        declared_inputs = data.get("inputs") or {}
        input_types = {}
        for k, v in (declared_inputs.items() if isinstance(declared_inputs, dict) else []):
            tname = v.get("type") if isinstance(v, dict) else v
            tp = _parse_type(tname)
            if tp is None:
                self.err(f"input {k!r}: unknown port type {tname!r} (known: {', '.join(sorted(T.PORT_TYPES))})",
                         doc, ("inputs", k), via=via)
            input_types[k] = tp
        # first pass: what each node offers, so references can be checked in any order
        offers: dict[str, dict] = {}     # local node name -> {port: (Ref in flattened graph, type)}
        kinds: dict[str, object] = {}
        flat: dict[str, NodeInstance] = {}
        for name, spec in raw_nodes.items():
            path = ("nodes", name)
            if not _NAME.match(str(name)) or name == "input":
                self.err(f"invalid node name {name!r}: use letters, digits, _ and - (and not 'input')", doc, path, node=name, via=via)
            if not isinstance(spec, dict):
                self.err("a node must be a mapping with `type:` (or `graph:`)", doc, path, node=name, via=via)
                continue
            for k in spec:
                if k not in _NODE_KEYS:
                    self.err(f"unknown key {k!r} (expected {', '.join(sorted(_NODE_KEYS))})", doc, path + (k,), node=name, via=via)
            if "graph" in spec:
                kinds[name] = ("graph", spec)
            elif "type" in spec:
                nt = N.get_node_type(spec["type"])
                if nt is None:
                    near = N.closest_names(str(spec["type"]))
                    hint = f" (did you mean {' or '.join(repr(n) for n in near)}?)" if near else " (`kagura nodes` lists them)"
                    self.err(f"unknown node type {spec['type']!r}{hint}", doc, path + ("type",), node=name, via=via)
                    continue
                kinds[name] = ("type", nt)
                offers[name] = {p: (Ref(prefix + name, p), s.type) for p, s in nt.outputs.items()}
            else:
                self.err("a node needs `type:` (a node type) or `graph:` (a subgraph file)", doc, path, node=name, via=via)
        # subgraphs are loaded before references are resolved (their outputs are ports)
        for name, (kind, spec) in list(kinds.items()):
            if kind != "graph":
                continue
            path = ("nodes", name)
            sub_file = Path(self._subst(spec["graph"], gparams, doc, path + ("graph",), name, via))
            if not sub_file.is_absolute():
                sub_file = (file.parent / sub_file)
            sub_params = self._subst(spec.get("params") or {}, gparams, doc, path + ("params",), name, via)
            sub_via = via + ((doc.file, doc.line(*path), name),)
            # the subgraph's inputs are bound to our references, resolved after this pass
            sub_bind = {}
            for port, ref in (spec.get("inputs") or {}).items():
                sub_bind[port] = (ref, doc, path + ("inputs", port))
            kinds[name] = ("graph", (spec, sub_file, sub_params, sub_via, sub_bind))
            offers[name] = None   # filled below
        # resolve a reference text to (Ref(s), type) in the flattened graph
        def resolve(text, rpath, node, port):
            if isinstance(text, list):
                items = [resolve(t, rpath + (i,), node, port) for i, t in enumerate(text)]
                if any(i is None for i in items):
                    return None
                return [r for r, _ in items], list[items[0][1]] if items else None
            if not isinstance(text, str) or "." not in text:
                self.err(f"input must reference an output as node.port, got {text!r}", doc, rpath, node=node, port=port, via=via)
                return None
            src, sport = text.rsplit(".", 1)
            if src == "input":
                if sport not in bindings and sport not in input_types:
                    self.err(f"no graph input {sport!r} (declared inputs: {', '.join(input_types) or 'none'})",
                             doc, rpath, node=node, port=port, via=via)
                    return None
                if sport not in bindings:
                    self.err(f"graph input {sport!r} is not connected (connect it where this graph is used as a subgraph)",
                             doc, rpath, node=node, port=port, via=via)
                    return None
                return bindings[sport]
            if src not in kinds:
                near = __import__("difflib").get_close_matches(src, list(kinds), 2)
                hint = f" (did you mean {' or '.join(near)}?)" if near else ""
                self.err(f"references unknown node {src!r}{hint}", doc, rpath, node=node, port=port, via=via)
                return None
            avail = offers.get(src)
            if avail is None:
                return None
            if sport not in avail:
                self.err(f"node {src!r} has no output {sport!r} (outputs: {', '.join(avail) or 'none'})",
                         doc, rpath, node=node, port=port, via=via)
                return None
            return avail[sport]
        # load subgraphs in dependency-free order: bind their inputs to already-known refs
        pending = [n for n, (k, _) in kinds.items() if k == "graph"]
        for name in pending:
            spec, sub_file, sub_params, sub_via, sub_bind = kinds[name][1]
            resolved_bind = {}
            for port, (ref, d, rpath) in sub_bind.items():
                r = resolve(self._subst(ref, gparams, d, rpath, name, via), rpath, name, port)
                if r is not None:
                    resolved_bind[port] = r
            loaded = self.load(sub_file, sub_params, sub_via, prefix + name + "/", resolved_bind)
            if loaded is None:
                offers[name] = {}
                continue
            sub_nodes, sub_outputs, sub_inputs = loaded
            for port in sub_bind:
                if port not in sub_inputs:
                    self.err(f"subgraph {sub_file.name} has no input {port!r} (inputs: {', '.join(sub_inputs) or 'none'})",
                             doc, ("nodes", name, "inputs", port), node=name, port=port, via=via)
            for port, tp in sub_inputs.items():
                if port not in sub_bind:
                    self.err(f"subgraph input {port!r} ({T.type_name(tp)}) is not connected",
                             doc, ("nodes", name, "inputs"), node=name, port=port, via=via)
                elif port in resolved_bind and tp is not None and not _compatible(resolved_bind[port][1], tp):
                    self.err(f"type mismatch: {T.type_name(resolved_bind[port][1])} into subgraph input of type {T.type_name(tp)}",
                             doc, ("nodes", name, "inputs", port), node=name, port=port, via=via)
            flat.update(sub_nodes)
            offers[name] = sub_outputs
        # typed nodes
        for name, (kind, nt) in kinds.items():
            if kind != "type":
                continue
            flat_name = prefix + name
            path = ("nodes", name)
            spec = raw_nodes[name]
            pvals = self._subst(spec.get("params") or {}, gparams, doc, path + ("params",), name, via)
            if not isinstance(pvals, dict):
                self.err("`params` must be a mapping", doc, path + ("params",), node=name, via=via)
                pvals = {}
            params = {}
            for pname, pval in pvals.items():
                ps = nt.params.get(pname)
                ppath = path + ("params", pname)
                if ps is None:
                    near = __import__("difflib").get_close_matches(pname, list(nt.params), 2)
                    hint = f" (did you mean {' or '.join(near)}?)" if near else f" (parameters: {', '.join(nt.params) or 'none'})"
                    self.err(f"unknown parameter{hint}", doc, ppath, node=name, port=pname, via=via)
                    continue
                if (why := ps.check(pval)) is not None:
                    self.err(f"bad value: {why}", doc, ppath, node=name, port=pname, via=via)
                    continue
                params[pname] = self._resolve_path(ps, pval, doc, ppath, name, via)
            for pname, ps in nt.params.items():
                if pname not in params and pname not in pvals:
                    if ps.required:
                        self.err(f"missing required parameter ({ps.type_text()}: {ps.meta.doc})", doc, path, node=name, port=pname, via=via)
                    else:
                        params[pname] = self._resolve_path(ps, ps.default, doc, path, name, via)
            inputs = {}
            for port, text in (spec.get("inputs") or {}).items():
                ipath = path + ("inputs", port)
                ps = nt.inputs.get(port)
                if ps is None:
                    self.err(f"unknown input port (inputs: {', '.join(nt.inputs) or 'none'})", doc, ipath, node=name, port=port, via=via)
                    continue
                text = self._subst(text, gparams, doc, ipath, name, via)
                if ps.is_list and isinstance(text, str):
                    text_r = resolve(text, ipath, name, port)
                else:
                    text_r = resolve(text, ipath, name, port)
                if text_r is None:
                    continue
                ref, tp = text_r
                if not _compatible(tp, ps.type):
                    self.err(f"type mismatch: {T.type_name(tp)} from {_refs_text(ref)} into input of type {ps.type_name}",
                             doc, ipath, node=name, port=port, via=via)
                    continue
                inputs[port] = ref
            for port, ps in nt.inputs.items():
                if port not in inputs and not ps.optional and port not in (spec.get("inputs") or {}):
                    self.err(f"missing required input ({ps.type_name})", doc, path, node=name, port=port, via=via)
            publish = spec.get("outputs") or []
            if isinstance(publish, str):
                publish = [publish]
            for p in publish:
                if p not in nt.outputs:
                    self.err(f"unknown output {p!r} (outputs: {', '.join(nt.outputs)})", doc, path + ("outputs",), node=name, via=via)
            flat[flat_name] = NodeInstance(flat_name, nt, params, inputs, list(publish), Loc(doc.file, doc.line(*path), via))
        outputs = {}
        for oname, text in (data.get("outputs") or {}).items():
            r = resolve(text, ("outputs", oname), None, oname)
            if r is not None:
                outputs[oname] = r
        meta = {"name": gparams["name"], "description": data.get("description", ""), "params": gparams}
        self.last_meta = meta
        return flat, outputs, input_types

    def _resolve_path(self, ps: N.ParamSpec, value, doc, path, node, via):
        if value is None or ps.kind == "value":
            return value
        p = Path(os.path.expanduser(str(value)))
        if ps.kind == "input_file":
            p = p if p.is_absolute() else self.cwd / p
            if not p.exists():
                hint = ""
                if Path(os.path.abspath(p)).is_relative_to(Path(os.path.abspath(self.out_dir))):
                    # the usual cause on a fresh checkout: a graph that reads another's results
                    hint = " (under the output folder: run the graph that writes it first)"
                self.err(f"file not found: {value}{hint}", doc, path, node=node, port=ps.name, via=via)
            return str(p)
        return str(p if p.is_absolute() else self.out_dir / p)


def _display_path(file: Path, cwd: Path) -> str:
    """A graph file as errors name it: relative to the working directory when inside it."""
    try:
        return str(file.resolve().relative_to(cwd))
    except ValueError:
        return str(file)


def _refs_text(ref) -> str:
    return ", ".join(str(r) for r in ref) if isinstance(ref, list) else str(ref)


def _parse_type(name):
    if not isinstance(name, str):
        return None
    m = re.fullmatch(r"list\[(\w+)\]", name)
    if m:
        inner = _parse_type(m.group(1))
        return list[inner] if inner is not None else None
    builtins = {t.__name__: t for t in T.JSON_TYPES}
    return T.PORT_TYPES.get(name) or builtins.get(name)


def _compatible(src, dst) -> bool:
    if src is None or dst is None:
        return True
    if typing.get_origin(dst) in (typing.Union, __import__("types").UnionType):
        return any(_compatible(src, a) for a in typing.get_args(dst) if a is not type(None))
    so, do = typing.get_origin(src), typing.get_origin(dst)
    if do is list:
        if so is list:
            return _compatible(typing.get_args(src)[0], typing.get_args(dst)[0])
        return False
    if so is list:
        return False
    if src is dst or (src is int and dst is float):
        return True
    return isinstance(src, type) and isinstance(dst, type) and issubclass(src, dst)


def load_graph(path, params: dict | None = None, *, out_dir="out", cwd=None) -> Graph:
    """Load and validate a graph file; raises GraphError listing every problem found.

    Parameters
    ----------
    path : str or Path
        The YAML graph file.
    params : dict, optional
        Graph parameter overrides (what ``--set name=value`` gives).
    out_dir : str or Path
        Folder that relative output paths resolve under.
    cwd : str or Path, optional
        Folder that relative input paths resolve against (default: the working directory).
    """
    cwd = Path(cwd or os.getcwd()).resolve()
    out_dir = Path(out_dir)
    out_dir = out_dir if out_dir.is_absolute() else cwd / out_dir
    N.registry()
    loader = _Loader(out_dir, cwd)
    loaded = loader.load(Path(path) if Path(path).is_absolute() else cwd / path, params or {})
    if loaded is None:
        raise GraphError(loader.errors)
    flat, outputs, input_types = loaded
    if input_types:
        for k, tp in input_types.items():
            loader.errors.append(Diagnostic(f"graph input {k!r} is not connected: this graph is meant to be used as a subgraph",
                                            file=str(path)))
    dag = nx.DiGraph()
    for name, inst in flat.items():
        dag.add_node(name)
    for name, inst in flat.items():
        for up in inst.upstream():
            if up in flat:
                dag.add_edge(up, name)
    if not nx.is_directed_acyclic_graph(dag):
        cycle = nx.find_cycle(dag)
        names = [a for a, _ in cycle] + [cycle[0][0]]
        first = flat[names[0]]
        where = ", ".join(f"{n} ({flat[n].loc.file}:{flat[n].loc.line})" for n in names[:-1])
        loader.errors.append(Diagnostic("cycle: " + " -> ".join(names) + f"; nodes on it: {where}",
                                        file=first.loc.file, line=first.loc.line, node=names[0], via=first.loc.via))
    if loader.errors:
        raise GraphError(loader.errors)
    meta = loader.last_meta
    return Graph(name=meta["name"], file=str(path), params=meta["params"], nodes=flat,
                 outputs={k: r for k, (r, _) in outputs.items()}, dag=dag, description=meta["description"])
