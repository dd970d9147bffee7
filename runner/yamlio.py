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
    pass


def _construct_mapping(loader, node):
    loader.flatten_mapping(node)
    mapping = LocDict()
    mapping.line = node.start_mark.line + 1
    for key_node, value_node in node.value:
        key = loader.construct_object(key_node, deep=True)
        try:
            hash(key)
        except TypeError:
            raise yaml.constructor.ConstructorError(
                None, None, "a mapping key must be a plain value", key_node.start_mark) from None
        if key in mapping:
            mapping.duplicates.append((key, key_node.start_mark.line + 1))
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
    try:
        return yaml.load(text, Loader=_LineLoader)  # noqa: S506 - SafeLoader subclass
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line = mark.line + 1 if mark else None
        column = f", column {mark.column + 1}" if mark else ""
        what = exc.problem or exc.context or "invalid YAML"
        raise DiagramError(Problem(f"YAML syntax error{column}: {what}", Location(file, line))) from None
    except yaml.YAMLError as exc:
        raise DiagramError(Problem(f"YAML error: {exc}", Location(file))) from None
    except RecursionError:
        raise DiagramError(Problem("YAML nested too deeply", Location(file))) from None


def load_file(path: Path):
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise DiagramError(Problem("diagram file not found", Location(str(path)))) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise DiagramError(Problem(f"cannot read diagram: {exc}", Location(str(path)))) from None
    return load_text(text, str(path))
