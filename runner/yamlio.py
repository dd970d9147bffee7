"""YAML loading that remembers line numbers (safe loader only).

Mappings become :class:`LocDict` and sequences :class:`LocList`; both know the line of
themselves and of each key or item, so that every problem in a diagram can name its
file:line.  Only PyYAML's ``SafeLoader`` constructors are used: no Python objects.
"""

from __future__ import annotations

from pathlib import Path

import yaml

from .errors import DiagramError, Location, Problem


class LocDict(dict):
    """A dict with ``line`` (of the mapping) and ``key_lines`` (line of each key)."""

    line: int | None = None

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.key_lines: dict = {}
        self.duplicates: list = []

    def line_of(self, key, default=None):
        return self.key_lines.get(key, self.line if default is None else default)


class LocList(list):
    """A list with ``line`` and ``item_lines``."""

    line: int | None = None

    def __init__(self, *args):
        super().__init__(*args)
        self.item_lines: list = []

    def line_of(self, index):
        try:
            return self.item_lines[index]
        except IndexError:
            return self.line


class _LineLoader(yaml.SafeLoader):
    def construct_object(self, node, deep=False):
        # PyYAML's own constructors raise ValueError & co. for values such as
        # ``2001-13-01`` (a timestamp with month 13) or ``!!int x``: give them a line
        try:
            return super().construct_object(node, deep)
        except (ValueError, TypeError, OverflowError, ArithmeticError, KeyError, AttributeError) as exc:
            raise yaml.constructor.ConstructorError(
                None, None, f"cannot read the value {_short(node)}: {exc}", node.start_mark) from None


def _short(node) -> str:
    value = getattr(node, "value", "")
    text = value if isinstance(value, str) else "..."
    return repr(text if len(text) <= 40 else text[:37] + "...")


def _construct_mapping(loader, node):
    # keys brought in by a merge (``<<: *base``) may be overridden by the mapping's own
    # keys without that being a duplicate; flatten_mapping puts them first
    own = sum(1 for key_node, _ in node.value if key_node.tag != "tag:yaml.org,2002:merge")
    loader.flatten_mapping(node)
    merged = len(node.value) - own
    mapping = LocDict()
    mapping.line = node.start_mark.line + 1
    own_keys = set()
    for i, (key_node, value_node) in enumerate(node.value):
        key = loader.construct_object(key_node, deep=True)
        try:
            hash(key)
        except TypeError:
            raise yaml.constructor.ConstructorError(
                None, None, "a mapping key must be a plain value", key_node.start_mark) from None
        if i >= merged:
            if key in own_keys:
                mapping.duplicates.append((key, key_node.start_mark.line + 1))
            own_keys.add(key)
        mapping[key] = loader.construct_object(value_node, deep=True)
        mapping.key_lines[key] = key_node.start_mark.line + 1
    return mapping


def _construct_sequence(loader, node):
    seq = LocList(loader.construct_object(child, deep=True) for child in node.value)
    seq.line = node.start_mark.line + 1
    seq.item_lines = [child.start_mark.line + 1 for child in node.value]
    return seq


_LineLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)
_LineLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_SEQUENCE_TAG, _construct_sequence)


def load_text(text: str, file: str | None = None):
    """Parse YAML text with line information.

    Raises
    ------
    DiagramError
        For syntax errors, with the file, line and column of the problem.
    """
    if not isinstance(text, str):
        raise DiagramError(Problem(f"expected YAML text, got {type(text).__name__}", Location(file)))
    try:
        return yaml.load(text, Loader=_LineLoader)  # noqa: S506 - SafeLoader subclass
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line = mark.line + 1 if mark else None
        column = f", column {mark.column + 1}" if mark else ""
        what = exc.problem or exc.context or "invalid YAML"
        if exc.context and exc.problem and exc.context not in what:
            what = f"{exc.context}: {what}" if isinstance(exc, (yaml.scanner.ScannerError,
                                                                 yaml.parser.ParserError)) else what
        if exc.context and exc.context_mark and mark is exc.problem_mark and exc.context_mark.line != mark.line:
            started = exc.context.replace("while parsing ", "").replace("while scanning ", "")
            what += f" ({started} started at line {exc.context_mark.line + 1})"
        kind = "YAML syntax error" if isinstance(exc, (yaml.scanner.ScannerError, yaml.parser.ParserError)) \
            else "YAML error"
        raise DiagramError(Problem(f"{kind}{column}: {what}", Location(file, line))) from None
    except yaml.reader.ReaderError as exc:
        line = text.count("\n", 0, exc.position) + 1 if isinstance(exc.position, int) else None
        char = exc.character
        char = (f"character {char!r}" if isinstance(char, str) else
                f"character #x{char:04x}" if isinstance(char, int) else "a character")
        raise DiagramError(Problem(f"YAML error: {char} is not allowed in a YAML file ({exc.reason})",
                                   Location(file, line))) from None
    except yaml.YAMLError as exc:
        raise DiagramError(Problem(f"YAML error: {exc}", Location(file))) from None
    except (RecursionError, MemoryError):
        raise DiagramError(Problem("YAML nested too deeply", Location(file))) from None


def load_file(path: Path):
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise DiagramError(Problem("diagram file not found", Location(str(path)))) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise DiagramError(Problem(f"cannot read diagram: {exc}", Location(str(path)))) from None
    return load_text(text, str(path))
