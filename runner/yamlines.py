"""YAML with line numbers: the one reader of every kagura file whose errors name a line.

Graph files (:mod:`kagura.runner.spec`), farm matrices (:mod:`kagura.runner.farm`), DanceDJ
sets, controller mappings and marker files all read YAML through this module, so they share
one set of safety rules and one way of finding the line a problem sits on::

    from kagura.runner.yamlines import YamlError, read_yaml

    doc = read_yaml("set.yaml", what="set file")
    doc.data                        # plain Python: dicts (string keys), lists, scalars
    doc.line("actions", 3)          # 1-based line of the 4th item of the top-level `actions`
    doc.where("actions", 3)         # "set.yaml:12", ready for an error message
    doc.duplicates                  # [(key path, first line, second line)] (allow_duplicates=True)

A key path is the tuple of mapping keys and list indexes that leads from the document's root to
a value; :meth:`YamlDoc.line` falls back to the nearest enclosing path that has a line, so a
caller may ask for a path deeper than the file goes. A mapping key's line is the line of the
key (where a reader looks for it), a list item's the line it starts on.

Safety (what a YAML file cannot do, whoever wrote it):

- no tags: a ``!!python/...`` or any other tag that is not one of YAML's plain scalar types
  (null, bool, int, float, str, binary, timestamp) is an error, never an object; mappings and
  sequences carry no tag at all (so no ``!!set``, ``!!omap``, and no ``<<`` merge keys);
- anchors and aliases expand to independent copies (changing one value leaves the others), an
  alias inside the collection it names is an error, and at most :data:`MAX_ALIAS_COPIES` values
  may be copied through aliases (a "billion laughs" file fails at once instead of filling memory);
- a value Python cannot hold as its type is an error naming its line, not a crash: an integer
  longer than Python's digit limit (4300 digits), a date that does not exist;
- the file must be a regular file: a FIFO or a device is refused before it is read (it would
  block the reader, or never end);
- mapping keys are strings (a key written ``1`` or ``[a, b]`` is its text as Python prints it),
  and a key given twice is an error at the second one, or with ``allow_duplicates=True``
  recorded in :attr:`YamlDoc.duplicates` (the last value wins) for a caller that reports every
  problem of a file together.

Every failure is a :class:`YamlError`: an :class:`~kagura.runner.errors.InputError` whose
message is ``file:line: what is wrong`` and whose ``file``, ``line`` and ``problem`` are there
for a caller that formats its own diagnostics. A document past one of the limits (integer
digits, nesting depth, alias copies) raises the subclass :class:`YamlLimitError`, so a caller
that reads unparseable text as plain text (``--set name=value``) still refuses those.
"""
from __future__ import annotations

import sys
from pathlib import Path

import yaml

from .errors import InputError
from .io import read_regular

__all__ = ["YamlDoc", "YamlError", "YamlLimitError", "read_yaml", "read_text", "parse_yaml", "MAX_ALIAS_COPIES"]

#: values an alias may copy, all aliases of a document together
MAX_ALIAS_COPIES = 100_000

# the C composer (libyaml) where present: 10x faster on big files, the same nodes and marks
_COMPOSER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
_PLAIN_COLLECTIONS = {"tag:yaml.org,2002:map", "tag:yaml.org,2002:seq"}


class YamlError(InputError):
    """A YAML file cannot be read: ``file:line: problem`` (``file: problem`` without a line)."""

    def __init__(self, file: str, line: int | None, problem: str):
        self.file, self.line, self.problem = file, line, problem
        super().__init__(f"{file}:{line}: {problem}" if line else f"{file}: {problem}")


class YamlLimitError(YamlError):
    """A YAML document past one of the reader's limits: an integer too long, nesting too deep,
    aliases copying too many values."""


class YamlDoc:
    """One YAML document as plain Python data, with the line of every key path.

    Attributes
    ----------
    file : str
        The file as messages name it.
    data : object
        The document: dicts with string keys, lists and scalars; None for an empty file.
    lines : dict
        ``{key path: 1-based line}``; the root's path is ``()``.
    duplicates : list of tuple
        ``(key path, first line, second line)`` for each key given twice in one mapping.
    """

    def __init__(self, file: str):
        self.file = file
        self.data = None
        self.lines: dict[tuple, int] = {}
        self.duplicates: list[tuple[tuple, int, int]] = []

    def line(self, *path) -> int | None:
        """Line of `path`, or of the nearest enclosing path that has one (None for an empty file)."""
        while path and path not in self.lines:
            path = path[:-1]
        return self.lines.get(path)

    def where(self, *path) -> str:
        """``file:line`` of `path` (``file`` alone for an empty file), for an error message."""
        line = self.line(*path)
        return f"{self.file}:{line}" if line else self.file

    def error(self, problem: str, *path) -> YamlError:
        """A :class:`YamlError` about `path`: ``raise doc.error("must be a list", "actions")``."""
        return YamlError(self.file, self.line(*path), problem)


class _Builder:
    """Builds plain data from composed YAML nodes, recording lines and enforcing the rules."""

    def __init__(self, doc: YamlDoc, allow_duplicates: bool):
        self.doc = doc
        self.allow_duplicates = allow_duplicates
        # a fresh constructor per document: PyYAML's keeps every node it built, so a shared one
        # would grow without end and be unsafe across threads
        self.scalars = yaml.constructor.SafeConstructor()
        self.built: set[int] = set()      # nodes built once: meeting one again is an alias
        self.open: set[int] = set()       # collections being built: an alias to one is a cycle
        self.copying = 0                  # > 0 inside an alias's copy
        self.copies = 0

    def build(self, node, path=()):
        key = id(node)
        if key in self.built:
            return self._copy(node, path)
        self.built.add(key)
        if not self.copying:
            self.doc.lines.setdefault(path, node.start_mark.line + 1)
        if isinstance(node, yaml.ScalarNode):
            return self._scalar(node)
        if node.tag not in _PLAIN_COLLECTIONS:
            raise yaml.constructor.ConstructorError(None, None, f"tag {node.tag!r} is not allowed", node.start_mark)
        self.open.add(key)
        try:
            if isinstance(node, yaml.SequenceNode):
                return [self.build(v, path + (i,)) for i, v in enumerate(node.value)]
            return self._mapping(node, path)
        finally:
            self.open.discard(key)

    def _scalar(self, node):
        try:
            # SafeConstructor knows only YAML's plain scalar types: any other tag raises
            return self.scalars.construct_object(node, deep=True)
        except ValueError as e:
            line = node.start_mark.line + 1
            if node.tag.endswith(":int"):
                digits = sum(c.isdigit() for c in node.value)
                raise YamlLimitError(self.doc.file, line, f"an integer of {digits} digits is too long "
                                     f"(at most {sys.get_int_max_str_digits()})") from None
            raise YamlError(self.doc.file, line, f"not a valid {node.tag.rsplit(':', 1)[-1]}: {e}") from None

    def _copy(self, node, path):
        """An alias: a fresh copy of the value built before, its lines those of the alias's place
        (the composer keeps no mark of an alias, so the enclosing key or list names it)."""
        if id(node) in self.open:
            raise YamlError(self.doc.file, self.doc.line(*path),
                            "not valid YAML: an alias refers to a collection that contains it")
        self.copies += 1
        if self.copies > MAX_ALIAS_COPIES:
            raise YamlLimitError(self.doc.file, self.doc.line(*path),
                                 f"not valid YAML: aliases copy more than {MAX_ALIAS_COPIES} values")
        self.built.discard(id(node))
        self.copying += 1
        try:
            return self.build(node, path)
        finally:
            self.copying -= 1
            self.built.add(id(node))

    def _mapping(self, node, path) -> dict:
        out = {}
        for k, v in node.value:
            name = str(self.build(k, path + ("<key>",)))
            if not self.copying:    # a copy's keys were checked, and their lines taken, where it was anchored
                line = k.start_mark.line + 1
                if name in out:
                    first = self.doc.lines[path + (name,)]
                    if not self.allow_duplicates:
                        raise YamlError(self.doc.file, line, f"duplicate key {name!r} (first defined on line {first})")
                    self.doc.duplicates.append((path + (name,), first, line))
                self.doc.lines[path + (name,)] = line
            out[name] = self.build(v, path + (name,))
        return out


def parse_yaml(text: str, file: str = "<string>", *, allow_duplicates: bool = False) -> YamlDoc:
    """Compose one YAML document safely and build it with its lines (see the module docs).

    Parameters
    ----------
    text : str
    file : str
        The name messages give the text.
    allow_duplicates : bool
        Record keys given twice in :attr:`YamlDoc.duplicates` instead of raising.

    Raises
    ------
    YamlError
        ``file:line: not valid YAML: ...`` for a syntax error, a refused tag or alias, or
        ``file:line: duplicate key ...``.
    """
    doc = YamlDoc(file)
    try:
        tree = yaml.compose(text, Loader=_COMPOSER)
        if tree is not None:
            doc.data = _Builder(doc, allow_duplicates).build(tree)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        problem = str(getattr(e, "problem", e))
        # libyaml stops at its own nesting limit (1,000 levels) before Python's recursion does
        error = YamlLimitError if "nesting depth" in problem else YamlError
        raise error(file, mark.line + 1 if mark else None, f"not valid YAML: {problem}") from None
    except RecursionError:
        raise YamlLimitError(file, None, "not valid YAML: nested too deeply") from None
    return doc


def read_yaml(path, *, shown: str | None = None, what: str = "file", allow_duplicates: bool = False) -> YamlDoc:
    """Read a UTF-8 YAML file with :func:`parse_yaml`.

    Parameters
    ----------
    path : str or Path
    shown : str, optional
        The name messages give the file (default: `path` as given).
    what : str
        What the file is, for the message when it cannot be read ("graph file", "marker file").
    allow_duplicates : bool
        As in :func:`parse_yaml`.

    Raises
    ------
    YamlError
        ``file: cannot read <what> (reason)`` (missing, unreadable, a FIFO or device),
        ``file:line: ... not UTF-8 text``, or as :func:`parse_yaml`.
    """
    shown = str(path) if shown is None else shown
    return parse_yaml(read_text(path, shown=shown, what=what), shown, allow_duplicates=allow_duplicates)


def read_text(path, *, shown: str | None = None, what: str = "file") -> str:
    """The text of a UTF-8 file that must be a regular file (a FIFO or device is refused
    before it is opened for reading: see :func:`kagura.runner.io.read_regular`).

    Raises
    ------
    YamlError
        ``file: cannot read <what> (reason)``, or ``file:line: cannot read <what> (not UTF-8
        text: ...)`` naming the line of the first byte that is not UTF-8.
    """
    shown = str(path) if shown is None else shown
    try:
        data = read_regular(Path(path))
    except OSError as e:
        raise YamlError(shown, None, f"cannot read {what} ({e.strerror})") from None
    except InputError as e:
        raise YamlError(shown, None, f"cannot read {what}: {str(e).removeprefix(f'{path}: ')}") from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise YamlError(shown, data.count(b"\n", 0, e.start) + 1,
                        f"cannot read {what} (not UTF-8 text: {e.reason} at byte {e.start})") from None
