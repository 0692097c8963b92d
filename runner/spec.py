"""Graph files: YAML (format version 1) to a validated, flattened graph.

Loading is safe (:mod:`kagura.runner.yamlines`: no tags, bounded aliases, duplicate keys
reported) and validates everything before any node runs. Every problem is collected, each with the file and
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
``${name}`` and ``${graph_dir}`` are built in. A parameter may refer to others; one that refers
to itself, directly or through others, is an error.

Every field is checked for its type (``name`` and ``doc`` are text, ``inputs`` a mapping, a
node's ``outputs`` a name or a list of names, ...), so a malformed file is a list of
``file:line`` errors, never a crash. Output paths are normalised (``sub/../x`` is ``x``) and
resolve under the output folder; input files must exist and be regular files or folders.
"""
from __future__ import annotations

import heapq
import os
import re
import typing
from dataclasses import dataclass, field
from pathlib import Path

from . import nodes as N
from . import types as T
from .errors import Diagnostic, GraphError, InputError
from .io import regular_file
from .yamlines import YamlDoc, YamlError, YamlLimitError, parse_yaml, read_yaml

__all__ = ["Ref", "NodeInstance", "Graph", "load_graph", "parse_overrides", "FORMAT_VERSION"]

FORMAT_VERSION = 1
_SUBST = re.compile(r"\$\{([A-Za-z_][A-Za-z0-9_]*)\}")
_NODE_KEYS = {"type", "graph", "params", "inputs", "outputs", "doc"}
_TOP_KEYS = {"kagura", "name", "description", "params", "inputs", "outputs", "nodes"}
_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_\-]*$")
#: {key: (accepted types, what it must be)} of the top level and of a node; None is "not given"
_TOP_FIELDS = {"name": (str, "text"), "description": (str, "text"),
               "inputs": (dict, "a mapping of input name: port type"),
               "outputs": (dict, "a mapping of output name: node.port")}
_NODE_FIELDS = {"type": (str, "a node type name"), "graph": (str, "a graph file name"),
                "params": ((dict, str), "a mapping of parameter: value"),
                "inputs": (dict, "a mapping of port: node.port"),
                "outputs": ((str, list), "an output name or a list of them"), "doc": (str, "text")}
#: parameters referring to parameters, deepest chain followed
_MAX_PARAM_DEPTH = 100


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
    #: the DAG's edges, (upstream node, downstream node), in the order the loader met them
    edges: list
    description: str = ""
    #: the folder relative output paths resolved under (the run's --out); None for a graph
    #: not made by :func:`load_graph`, whose outputs are then checked only for overwrites
    out_dir: Path | None = None

    def order(self) -> list[str]:
        return topological_order(self.nodes, self.edges)

    @property
    def dag(self):
        """The DAG as a ``networkx.DiGraph``."""
        return _digraph(self.nodes, self.edges)


def _digraph(nodes, edges):
    """A ``networkx.DiGraph`` of `nodes` and `edges`, in their order (networkx is imported
    here, by what asks for one: a drawing, a cycle's report)."""
    import networkx as nx

    dag = nx.DiGraph()
    dag.add_nodes_from(nodes)
    dag.add_edges_from(edges)
    return dag


def topological_order(nodes, edges) -> list[str]:
    """`nodes` in topological order over `edges` ((upstream, downstream) pairs), the smallest
    name first among those ready: networkx's lexicographical_topological_sort, without
    importing networkx (a third of kagura's start-up, which every command pays). The nodes on
    a cycle, and those after them, are left out."""
    downstream = {n: [] for n in nodes}
    waiting = dict.fromkeys(nodes, 0)
    for up, down in dict.fromkeys(edges):   # an input taken twice from one node is one edge
        downstream[up].append(down)
        waiting[down] += 1
    ready = [n for n, k in waiting.items() if k == 0]
    heapq.heapify(ready)
    out = []
    while ready:
        n = heapq.heappop(ready)
        out.append(n)
        for d in downstream[n]:
            waiting[d] -= 1
            if waiting[d] == 0:
                heapq.heappush(ready, d)
    return out


def parse_value(text: str, where: str = "<value>"):
    """A ``--set`` value or a farm CSV cell: YAML (``120`` is a number, ``[a, b]`` a list) read
    by :mod:`kagura.runner.yamlines`' rules, or the text itself when it is not valid YAML.

    Raises
    ------
    YamlLimitError
        ``where: ...``: an integer too long, nesting too deep, aliases copying too much (refused,
        not read as text).
    """
    try:
        return parse_yaml(text, where).data
    except YamlLimitError:
        raise
    except YamlError:
        return text


def parse_overrides(items: list[str]) -> dict:
    """``["a=1", "b=x.usda"]`` -> ``{"a": 1, "b": "x.usda"}`` (values as :func:`parse_value`).

    Raises
    ------
    GraphError
        An item without ``=``, or a value past a limit of :func:`parse_value`.
    """
    out = {}
    for item in items:
        if "=" not in item:
            raise GraphError([Diagnostic(f"--set {item!r}: expected name=value")])
        k, v = item.split("=", 1)
        try:
            out[k.strip()] = parse_value(v, f"--set {k.strip()}")
        except YamlLimitError as e:
            raise GraphError([Diagnostic(e.problem, file=e.file)]) from None
    return out


# --------------------------------------------------------------------------- loader
@dataclass
class _Scope:
    """One graph file while it loads: where it sits, its parameters and what its nodes offer."""

    file: Path
    doc: YamlDoc
    data: dict
    via: tuple              # the subgraph nodes that include this file, outermost first
    prefix: str             # its nodes' names in the flattened graph start with this
    bindings: dict          # graph input -> (Ref, type) bound by the including graph
    gparams: dict
    input_types: dict = field(default_factory=dict)
    specs: dict = field(default_factory=dict)     # local node name -> its mapping, fields of a wrong type left out
    kinds: dict = field(default_factory=dict)     # local node name -> ("type", NodeType) | ("graph", plan)
    offers: dict = field(default_factory=dict)    # local node name -> {port: (Ref, type)}; None: not yet loaded
    flat: dict = field(default_factory=dict)      # flattened name -> NodeInstance


class _Loader:
    def __init__(self, out_dir: Path, cwd: Path):
        self.out_dir = out_dir
        self.cwd = cwd
        self.errors: list[Diagnostic] = []
        self.stack: list[str] = []
        #: (file, key path) of values whose ${...} could not be substituted: not checked further
        self.unsubstituted: set[tuple] = set()

    def err(self, msg, doc: YamlDoc | None, path=(), node=None, port=None, via=()):
        self.errors.append(Diagnostic(msg, file=doc.file if doc else None,
                                      line=doc.line(*path) if doc else None, node=node, port=port, via=via))

    def load(self, file: Path, overrides: dict, via=(), prefix="", bindings=None):
        """Load `file`; returns (nodes dict, outputs {name: (Ref, type)}, meta) or None."""
        file = Path(file)
        shown = _display_path(file, self.cwd)
        if str(file.resolve()) in self.stack:
            self.err("subgraph includes itself: " + " -> ".join(self.stack + [str(file.resolve())]), None, via=via)
            return None
        try:
            doc = read_yaml(file, shown=shown, what="graph file", allow_duplicates=True)
        except YamlError as e:
            self.errors.append(Diagnostic(e.problem, file=e.file, line=e.line, via=via))
            return None
        data = doc.data
        if not isinstance(data, dict):
            self.err("a graph file must be a mapping with `kagura: 1` and `nodes:`", doc, via=via)
            return None
        for path, first, second in doc.duplicates:
            what = "node" if path[:1] == ("nodes",) and len(path) == 2 else "key"
            self.errors.append(Diagnostic(f"duplicate {what} name {path[-1]!r} (first defined on line {first})",
                                          file=shown, line=second, node=path[-1] if what == "node" else None, via=via))
        version = data.get("kagura")
        if version != FORMAT_VERSION or isinstance(version, bool):
            self.err(f"missing or unsupported format version: expected `kagura: {FORMAT_VERSION}`, "
                     f"got {_brief(version)}", doc, ("kagura",), via=via)
        for k in data:
            if k not in _TOP_KEYS:
                self.err(f"unknown top-level key {k!r} (expected one of {sorted(_TOP_KEYS)})", doc, (k,), via=via)
        data = self._typed_fields(data, _TOP_FIELDS, doc, (), via=via)
        self.stack.append(str(file.resolve()))
        try:
            return self._load_body(file, doc, data, overrides, via, prefix, bindings or {})
        finally:
            self.stack.pop()

    def _typed_fields(self, mapping: dict, fields: dict, doc, path, node=None, via=()) -> dict:
        """`mapping` without the keys of `fields` whose value is not of its type, an error
        recorded for each (so later stages see only what they can use)."""
        out = dict(mapping)
        for key, (kinds, what) in fields.items():
            value = mapping.get(key)
            if value is not None and not isinstance(value, kinds):
                self.err(f"`{key}` must be {what}, got {_brief(value)}", doc, path + (key,), node=node, via=via)
                del out[key]
        return out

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

    def _subst(self, value, gparams, doc, path, node, via, seen=()):
        """`value` with its ``${name}`` references replaced, recursively (a whole-string reference
        keeps the parameter's type); `seen` holds the parameters being expanded, so a cycle is
        an error naming it rather than an endless recursion."""
        if isinstance(value, str):
            names = _SUBST.findall(value)
            port = path[-1] if path else None
            for n in names:
                if n in seen or len(seen) >= _MAX_PARAM_DEPTH:
                    chain = " -> ".join(f"${{{p}}}" for p in seen + (n,))
                    problem = (f"graph parameter {seen[0]!r} refers to itself ({chain})" if n in seen else
                               f"graph parameters refer to each other more than {_MAX_PARAM_DEPTH} deep")
                    self.err(problem, doc, path, node=node, port=port, via=via)
                    self.unsubstituted.add((doc.file, path))
                    return value
            missing = [n for n in names if n not in gparams]
            for n in missing:
                self.err(f"unresolved ${{{n}}}: no graph parameter {n!r} (declare it under `params:` or pass --set {n}=...)",
                         doc, path, node=node, port=port, via=via)
            if missing:
                self.unsubstituted.add((doc.file, path))
                return value
            m = _SUBST.fullmatch(value)
            if m:
                return self._subst(gparams[m.group(1)], gparams, doc, path, node, via, seen + (m.group(1),))
            return _SUBST.sub(lambda mm: str(self._subst(gparams[mm.group(1)], gparams, doc, path, node, via,
                                                         seen + (mm.group(1),))), value)
        if isinstance(value, list):
            return [self._subst(v, gparams, doc, path + (i,), node, via, seen) for i, v in enumerate(value)]
        if isinstance(value, dict):
            return {k: self._subst(v, gparams, doc, path + (k,), node, via, seen) for k, v in value.items()}
        return value

    def _load_body(self, file, doc, data, overrides, via, prefix, bindings):
        g = _Scope(file, doc, data, via, prefix, bindings, self._graph_params(file, doc, data, overrides, via))
        raw_nodes = data.get("nodes")
        if not isinstance(raw_nodes, dict) or not raw_nodes:
            self.err("`nodes` must be a non-empty mapping of node name: {type: ..., ...}", doc, ("nodes",), via=via)
            raw_nodes = {}
        self._declare_inputs(g)
        # what each node offers is known before any reference is checked, so order is free
        for name, spec in raw_nodes.items():
            self._declare_node(g, name, spec)
        # subgraphs are loaded before references are resolved (their outputs are ports)
        graphs = [name for name, (kind, _) in g.kinds.items() if kind == "graph"]
        for name in graphs:
            self._plan_subgraph(g, name)
        for name in graphs:
            self._load_subgraph(g, name)
        for name, (kind, nt) in g.kinds.items():
            if kind == "type":
                g.flat[prefix + name] = self._typed_node(g, name, nt, g.specs[name])
        outputs = {}
        for oname, text in (data.get("outputs") or {}).items():
            r = self._resolve(g, text, ("outputs", oname), None, oname)
            if r is not None:
                outputs[oname] = r
        self.last_meta = {"name": g.gparams["name"], "description": data.get("description") or "", "params": g.gparams}
        return g.flat, outputs, g.input_types

    def _declare_inputs(self, g: _Scope) -> None:
        """The graph's typed entry points (``inputs:``), into `g.input_types`."""
        declared = g.data.get("inputs") or {}
        for k, v in (declared.items() if isinstance(declared, dict) else []):
            tname = v.get("type") if isinstance(v, dict) else v
            tp = _parse_type(tname)
            if tp is None:
                self.err(f"input {k!r}: unknown port type {tname!r} (known: {', '.join(sorted(T.PORT_TYPES))})",
                         g.doc, ("inputs", k), via=g.via)
            g.input_types[k] = tp

    def _declare_node(self, g: _Scope, name, spec) -> None:
        """First pass over one node: its kind (type or subgraph) and, for a typed node, its outputs."""
        path, doc, via = ("nodes", name), g.doc, g.via
        if not _NAME.match(str(name)) or name == "input":
            self.err(f"invalid node name {name!r}: use letters, digits, _ and - (and not 'input')", doc, path, node=name, via=via)
        if not isinstance(spec, dict):
            self.err("a node must be a mapping with `type:` (or `graph:`)", doc, path, node=name, via=via)
            return
        for k in spec:
            if k not in _NODE_KEYS:
                self.err(f"unknown key {k!r} (expected {', '.join(sorted(_NODE_KEYS))})", doc, path + (k,), node=name, via=via)
        given = spec
        spec = g.specs[name] = self._typed_fields(spec, _NODE_FIELDS, doc, path, node=name, via=via)
        if any(k in given and k not in spec for k in ("type", "graph")):
            return      # said above: its kind is not known
        if "graph" in spec:
            g.kinds[name] = ("graph", spec)
        elif "type" in spec:
            nt = N.get_node_type(spec["type"])
            if nt is None:
                near = N.closest_names(str(spec["type"]))
                hint = f" (did you mean {' or '.join(repr(n) for n in near)}?)" if near else " (`kagura nodes` lists them)"
                self.err(f"unknown node type {spec['type']!r}{hint}", doc, path + ("type",), node=name, via=via)
                return
            g.kinds[name] = ("type", nt)
            g.offers[name] = {p: (Ref(g.prefix + name, p), s.type) for p, s in nt.outputs.items()}
        else:
            self.err("a node needs `type:` (a node type) or `graph:` (a subgraph file)", doc, path, node=name, via=via)

    def _plan_subgraph(self, g: _Scope, name) -> None:
        """A subgraph node's file, parameters and input bindings (resolved when it is loaded)."""
        spec = g.kinds[name][1]
        path = ("nodes", name)
        sub_file = self._subst(spec["graph"], g.gparams, g.doc, path + ("graph",), name, g.via)
        if not isinstance(sub_file, str):
            self.err(f"`graph` must be a graph file name, got {_brief(sub_file)}", g.doc, path + ("graph",),
                     node=name, via=g.via)
            g.kinds[name] = ("graph", None)     # not loaded; references to it are not checked
            g.offers[name] = None
            return
        sub_file = Path(sub_file)
        if not sub_file.is_absolute():
            sub_file = g.file.parent / sub_file
        sub_params = self._subst(spec.get("params") or {}, g.gparams, g.doc, path + ("params",), name, g.via)
        if not isinstance(sub_params, dict):
            self.err("`params` must be a mapping", g.doc, path + ("params",), node=name, via=g.via)
            sub_params = {}
        sub_via = g.via + ((g.doc.file, g.doc.line(*path), name),)
        sub_bind = {port: (ref, path + ("inputs", port)) for port, ref in (spec.get("inputs") or {}).items()}
        g.kinds[name] = ("graph", (spec, sub_file, sub_params, sub_via, sub_bind))
        g.offers[name] = None   # its outputs, once loaded

    def _load_subgraph(self, g: _Scope, name) -> None:
        """Load a subgraph with its inputs bound to our references; its nodes join `g.flat`."""
        if g.kinds[name][1] is None:
            return
        spec, sub_file, sub_params, sub_via, sub_bind = g.kinds[name][1]
        doc, via = g.doc, g.via
        bound = {}
        for port, (ref, rpath) in sub_bind.items():
            r = self._resolve(g, self._subst(ref, g.gparams, doc, rpath, name, via), rpath, name, port)
            if r is not None:
                bound[port] = r
        loaded = self.load(sub_file, sub_params, sub_via, g.prefix + name + "/", bound)
        if loaded is None:
            g.offers[name] = {}
            return
        sub_nodes, sub_outputs, sub_inputs = loaded
        for port in sub_bind:
            if port not in sub_inputs:
                self.err(f"subgraph {sub_file.name} has no input {port!r} (inputs: {', '.join(sub_inputs) or 'none'})",
                         doc, ("nodes", name, "inputs", port), node=name, port=port, via=via)
        for port, tp in sub_inputs.items():
            if port not in sub_bind:
                self.err(f"subgraph input {port!r} ({T.type_name(tp)}) is not connected",
                         doc, ("nodes", name, "inputs"), node=name, port=port, via=via)
            elif port in bound and tp is not None and not _compatible(bound[port][1], tp):
                self.err(f"type mismatch: {T.type_name(bound[port][1])} into subgraph input of type {T.type_name(tp)}",
                         doc, ("nodes", name, "inputs", port), node=name, port=port, via=via)
        g.flat.update(sub_nodes)
        g.offers[name] = sub_outputs

    def _resolve(self, g: _Scope, text, rpath, node, port):
        """A reference text (``node.port``, ``input.port`` or a list of them) as (Ref(s), type)
        in the flattened graph, or None after recording why not."""
        doc, via = g.doc, g.via
        if isinstance(text, list):
            items = [self._resolve(g, t, rpath + (i,), node, port) for i, t in enumerate(text)]
            if any(i is None for i in items):
                return None
            return [r for r, _ in items], list[items[0][1]] if items else None
        if not isinstance(text, str) or "." not in text:
            what = "an output" if node is None else "an input"
            self.err(f"{what} must reference a node's output as node.port, got {_brief(text)}", doc, rpath,
                     node=node, port=port, via=via)
            return None
        src, sport = text.rsplit(".", 1)
        if src == "input":
            if sport not in g.bindings and sport not in g.input_types:
                self.err(f"no graph input {sport!r} (declared inputs: {', '.join(g.input_types) or 'none'})",
                         doc, rpath, node=node, port=port, via=via)
                return None
            if sport not in g.bindings:
                self.err(f"graph input {sport!r} is not connected (connect it where this graph is used as a subgraph)",
                         doc, rpath, node=node, port=port, via=via)
                return None
            return g.bindings[sport]
        if src not in g.kinds:
            near = __import__("difflib").get_close_matches(src, list(g.kinds), 2)
            hint = f" (did you mean {' or '.join(near)}?)" if near else ""
            self.err(f"references unknown node {src!r}{hint}", doc, rpath, node=node, port=port, via=via)
            return None
        avail = g.offers.get(src)
        if avail is None:
            return None
        if sport not in avail:
            self.err(f"node {src!r} has no output {sport!r} (outputs: {', '.join(avail) or 'none'})",
                     doc, rpath, node=node, port=port, via=via)
            return None
        return avail[sport]

    def _typed_node(self, g: _Scope, name, nt: N.NodeType, spec: dict) -> NodeInstance:
        """One node of a registered type: its checked parameters, inputs and published outputs."""
        path = ("nodes", name)
        params = self._node_params(g, name, nt, spec)
        inputs = self._node_inputs(g, name, nt, spec)
        publish = spec.get("outputs") or []
        if isinstance(publish, str):
            publish = [publish]
        for p in publish:
            if not isinstance(p, str) or p not in nt.outputs:
                self.err(f"unknown output {_brief(p)} (outputs: {', '.join(nt.outputs)})", g.doc, path + ("outputs",), node=name, via=g.via)
        return NodeInstance(g.prefix + name, nt, params, inputs, list(publish), Loc(g.doc.file, g.doc.line(*path), g.via))

    def _node_params(self, g: _Scope, name, nt: N.NodeType, spec: dict) -> dict:
        """A typed node's parameters: substituted, checked against the node type, defaults filled."""
        path, doc, via = ("nodes", name), g.doc, g.via
        pvals = self._subst(spec.get("params") or {}, g.gparams, doc, path + ("params",), name, via)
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
            if any(f == doc.file and p[:len(ppath)] == ppath for f, p in self.unsubstituted):
                continue    # its ${...} is the error, said already
            if (why := ps.check(pval)) is not None:
                self.err(f"bad value: {why if len(why) <= 160 else why[:157] + '...'}", doc, ppath,
                         node=name, port=pname, via=via)
                continue
            params[pname] = self._resolve_path(ps, pval, doc, ppath, name, via)
        for pname, ps in nt.params.items():
            if pname not in params and pname not in pvals:
                if ps.required:
                    self.err(f"missing required parameter ({ps.type_text()}: {ps.meta.doc})", doc, path, node=name, port=pname, via=via)
                else:
                    params[pname] = self._resolve_path(ps, ps.default, doc, path, name, via)
        return params

    def _node_inputs(self, g: _Scope, name, nt: N.NodeType, spec: dict) -> dict:
        """A typed node's inputs: each reference resolved and its type checked against the port."""
        path, doc, via = ("nodes", name), g.doc, g.via
        given = spec.get("inputs") or {}
        inputs = {}
        for port, text in given.items():
            ipath = path + ("inputs", port)
            ps = nt.inputs.get(port)
            if ps is None:
                self.err(f"unknown input port (inputs: {', '.join(nt.inputs) or 'none'})", doc, ipath, node=name, port=port, via=via)
                continue
            resolved = self._resolve(g, self._subst(text, g.gparams, doc, ipath, name, via), ipath, name, port)
            if resolved is None:
                continue
            ref, tp = resolved
            if not _compatible(tp, ps.type):
                self.err(f"type mismatch: {T.type_name(tp)} from {_refs_text(ref)} into input of type {ps.type_name}",
                         doc, ipath, node=name, port=port, via=via)
                continue
            inputs[port] = ref
        for port, ps in nt.inputs.items():
            if port not in inputs and not ps.optional and port not in given:
                self.err(f"missing required input ({ps.type_name})", doc, path, node=name, port=port, via=via)
        return inputs

    def _resolve_path(self, ps: N.ParamSpec, value, doc, path, node, via):
        """A file parameter as its node uses it: an input against the working directory, checked
        to exist and to be a regular file or folder (a FIFO would block the cache key); an output
        under the output folder, normalised (``sub/../x`` is ``x``), so the output checks judge
        the very path the node writes."""
        if value is None or ps.kind == "value":
            return value
        if isinstance(value, (list, tuple)):     # a list of files (list[str] with InputFile)
            return [self._resolve_path(ps, v, doc, path, node, via) for v in value]
        if "\0" in str(value):
            self.err("a path cannot contain a NUL character", doc, path, node=node, port=ps.name, via=via)
            return str(value)
        p = Path(os.path.expanduser(str(value)))
        if ps.kind == "input_file":
            p = p if p.is_absolute() else self.cwd / p
            try:
                if not p.exists():
                    hint = ""
                    if Path(os.path.abspath(p)).is_relative_to(Path(os.path.abspath(self.out_dir))):
                        # the usual cause on a fresh checkout: a graph that reads another's results
                        hint = " (under the output folder: run the graph that writes it first)"
                    self.err(f"file not found: {value}{hint}", doc, path, node=node, port=ps.name, via=via)
                else:
                    regular_file(str(p))
            except InputError as e:
                self.err(str(e), doc, path, node=node, port=ps.name, via=via)
            except OSError as e:     # a name too long, a folder we may not enter
                self.err(f"cannot use {_brief(str(value))}: {e.strerror}", doc, path, node=node, port=ps.name, via=via)
            return str(p)
        return os.path.normpath(p if p.is_absolute() else self.out_dir / p)


def _display_path(file: Path, cwd: Path) -> str:
    """A graph file as errors name it: relative to the working directory when inside it."""
    try:
        return str(file.resolve().relative_to(cwd))
    except ValueError:
        return str(file)


def _brief(value, width: int = 60) -> str:
    """`value` as Python prints it, cut to `width` characters: a message quotes what it found
    without pasting a whole document (or a 5,000-digit number) into it."""
    text = repr(value)
    return text if len(text) <= width else text[:width - 3] + "..."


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
        Folder that relative output paths resolve under (kept as ``Graph.out_dir``, where the
        output checks of a run, a farm and ``kagura validate`` hold outputs).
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
    edges = [(up, name) for name, inst in flat.items() for up in inst.upstream() if up in flat]
    if len(topological_order(flat, edges)) < len(flat):
        import networkx as nx

        cycle = nx.find_cycle(_digraph(flat, edges))
        names = [a for a, _ in cycle] + [cycle[0][0]]
        first = flat[names[0]]
        where = ", ".join(f"{n} ({flat[n].loc.file}:{flat[n].loc.line})" for n in names[:-1])
        loader.errors.append(Diagnostic("cycle: " + " -> ".join(names) + f"; nodes on it: {where}",
                                        file=first.loc.file, line=first.loc.line, node=names[0], via=first.loc.via))
    if loader.errors:
        raise GraphError(loader.errors)
    meta = loader.last_meta
    return Graph(name=meta["name"], file=str(path), params=meta["params"], nodes=flat,
                 outputs={k: r for k, (r, _) in outputs.items()}, edges=edges, description=meta["description"],
                 out_dir=out_dir)
