"""Files of the workbench: paths kept inside FOLDER, the diagram listing, and saving
parameter overrides back into a diagram's YAML without disturbing the rest of it.

Paths
    A path from the page is relative to FOLDER (``diagrams/motor_pid.yaml``) or names a
    shipped diagram (``shipped:motor_pid``).  :func:`resolve` refuses absolute paths,
    ``..`` parts, NUL bytes and anything whose real path (symlinks followed) leaves
    FOLDER with :class:`PathRefused`, which the server answers with 404 - the same answer
    as for a file that does not exist, so that a probe learns nothing about the disk.

Saving
    :func:`save_overrides` changes ``block.param`` and ``time.KEY`` values of a diagram
    file.  It reads the file with ruamel.yaml's round-trip loader only to find where each
    value is written (line and column), then replaces just that value's text in the
    original file, so every other byte - comments, alignment, flow mappings, quoting,
    blank lines - stays as it was.  A key the file does not write yet is added by a
    ruamel.yaml round-trip dump (comments kept, spacing may be normalized; the diff shows
    it).  The result is checked by parsing it again with simwire's safe loader: the new
    document must equal the old one with exactly the requested values changed.  The
    preview is a unified diff (difflib); a confirmed save writes a temporary file next
    to the diagram and renames it over the diagram (atomic on POSIX and Windows).
"""

from __future__ import annotations

import difflib
import io
import os
import tempfile
from pathlib import Path

from ..errors import DiagramError

SHIPPED = "shipped:"
#: folders never listed (results, environments, caches, version control)
SKIP_DIRS = {"out", ".git", ".venv", "venv", "node_modules", "__pycache__", ".tox", ".mypy_cache",
             ".pytest_cache", "build", "dist"}
#: diagram files larger than this are not listed (and not opened by the listing)
MAX_LISTED_BYTES = 1 << 20
MAX_LISTED_FILES = 2000


class PathRefused(Exception):
    """A path outside FOLDER, malformed, or naming no file: the server answers 404."""


# ----------------------------------------------------------------------------- paths
def _shipped(name: str) -> Path:
    from ..diagram import find_diagram, shipped_diagrams
    if name not in shipped_diagrams():  # only the listed names: no traversal through the package
        raise PathRefused(f"no shipped diagram '{name}'")
    path = find_diagram(name)
    if not path.is_file():
        raise PathRefused(f"no shipped diagram '{name}'")
    return path


def inside(folder: Path, path: Path) -> bool:
    """Whether ``path`` (symlinks followed) is inside ``folder`` (resolved)."""
    try:
        Path(path).resolve(strict=False).relative_to(Path(folder).resolve())
        return True
    except (ValueError, OSError, RuntimeError):
        return False


def resolve(folder, rel, *, must_exist=True, shipped_ok=True) -> Path:
    """The file a page path names: inside ``folder`` or a shipped diagram.

    Raises
    ------
    PathRefused
        Not a string, empty, absolute, with ``..`` or NUL, leaving ``folder`` through a
        symlink, or (``must_exist``) no such file.
    """
    if not isinstance(rel, str) or not rel.strip() or "\x00" in rel or len(rel) > 4096:
        raise PathRefused("not a path")
    if rel.startswith(SHIPPED):
        if not shipped_ok:
            raise PathRefused("shipped diagrams are read-only")
        return _shipped(rel[len(SHIPPED):])
    rel_path = Path(rel.replace("\\", "/"))
    if rel.startswith(("/", "\\")) or rel_path.is_absolute() or rel_path.drive or ":" in rel_path.parts[0]:
        raise PathRefused("absolute paths are refused")
    if any(part == ".." for part in rel_path.parts):
        raise PathRefused("'..' is refused")
    root = Path(folder).resolve()
    candidate = root / rel_path
    try:
        real = candidate.resolve(strict=False)
    except (OSError, RuntimeError) as exc:  # a symlink loop
        raise PathRefused(str(exc)) from None
    if not inside(root, real):
        raise PathRefused("outside the folder")
    if must_exist and not real.is_file():
        raise PathRefused("no such file")
    return real


def display_path(folder, path) -> str:
    """The page's name of a file: relative to ``folder`` (``/``-separated) or ``shipped:NAME``."""
    path = Path(path).resolve()
    try:
        return path.relative_to(Path(folder).resolve()).as_posix()
    except ValueError:
        pass
    from ..diagram import find_diagram, shipped_diagrams
    for name in shipped_diagrams():
        try:
            if find_diagram(name).resolve() == path:
                return SHIPPED + name
        except OSError:
            continue
    return path.name


def is_diagram_text(text: str) -> bool:
    """A YAML mapping with a ``blocks`` mapping: what a diagram file looks like."""
    import yaml
    try:
        doc = yaml.safe_load(text)
    except (yaml.YAMLError, RecursionError, ValueError):
        return False
    return isinstance(doc, dict) and isinstance(doc.get("blocks"), dict)


def list_diagrams(folder, shipped=True) -> list:
    """``[{"name", "path", "source"}]``: the diagram files under ``folder`` (symlinks out
    of it, results folders and environments skipped), then the shipped diagrams."""
    root = Path(folder).resolve()
    found = []
    for dirpath, dirnames, filenames in os.walk(root, followlinks=False):
        dirnames[:] = sorted(d for d in dirnames if d not in SKIP_DIRS and not d.startswith("."))
        for name in sorted(filenames):
            if not name.endswith((".yaml", ".yml")) or len(found) >= MAX_LISTED_FILES:
                continue
            path = Path(dirpath) / name
            if not inside(root, path):
                continue
            try:
                if path.stat().st_size > MAX_LISTED_BYTES:
                    continue
                text = path.read_text(encoding="utf-8")
            except (OSError, UnicodeDecodeError):
                continue
            if is_diagram_text(text):
                rel = path.relative_to(root).as_posix()
                found.append({"name": rel.rsplit(".", 1)[0], "path": rel, "source": "folder"})
    if shipped:
        from ..diagram import shipped_diagrams
        found += [{"name": n, "path": SHIPPED + n, "source": "shipped"} for n in shipped_diagrams()]
    return found


# ----------------------------------------------------------------------------- saving
def _split_key(key):
    """``("blocks", block, param)`` or ``("time", key)`` of an override key; DiagramError else."""
    if not isinstance(key, str) or "." not in key:
        raise DiagramError(f"'{key}': expected block.param or time.KEY")
    head, _, tail = key.partition(".")
    if not head or not tail or "." in tail:
        raise DiagramError(f"'{key}': expected block.param or time.KEY")
    if "/" in head:
        raise DiagramError(f"'{key}': a sub-diagram's parameter is saved in the sub-diagram's own file")
    return ("time", tail) if head == "time" else ("blocks", head, tail)


def value_text(value) -> str:
    """YAML text of one override value (the text the page sent, else its YAML form)."""
    if isinstance(value, str):
        text = value.strip()
        if not text or "\n" in text or "\r" in text:
            raise DiagramError(f"value {value!r}: expected one line of YAML (a number, an expression, a list)")
        return text
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(value_text(v) for v in value) + "]"
    raise DiagramError(f"value {value!r}: expected a number, an expression text or a list")


def _container(doc, parts):
    """The ruamel mapping holding the override's key, or None when it is not written."""
    if parts[0] == "time":
        node = doc.get("time")
        return node if hasattr(node, "lc") and isinstance(node, dict) else None
    blocks = doc.get("blocks")
    if not isinstance(blocks, dict) or parts[1] not in blocks:
        raise DiagramError(f"no block '{parts[1]}' in the diagram"
                           + (f" (blocks: {', '.join(map(str, blocks))})" if isinstance(blocks, dict) else ""))
    node = blocks[parts[1]]
    if not isinstance(node, dict):
        raise DiagramError(f"block '{parts[1]}' is not a mapping")
    return node


def _offset(lines_start, line, col):
    return lines_start[line] + col


def _scalar_end(text, start, flow):
    """End offset of the YAML value starting at ``start`` (quoted, bracketed or plain)."""
    ch = text[start]
    if ch in "'\"":
        i = start + 1
        while i < len(text):
            if text[i] == "\\" and ch == '"':
                i += 2
                continue
            if text[i] == ch:
                if ch == "'" and text[i + 1:i + 2] == "'":
                    i += 2
                    continue
                return i + 1
            if text[i] == "\n":
                break
            i += 1
        return None
    if ch in "[{":
        depth, i, quote = 0, start, None
        while i < len(text):
            c = text[i]
            if quote:
                if c == quote:
                    quote = None
            elif c in "'\"":
                quote = c
            elif c in "[{":
                depth += 1
            elif c in "]}":
                depth -= 1
                if depth == 0:
                    return i + 1
            elif c == "\n" or c == "#" and text[i - 1] in " \t":
                return None  # a multi-line or commented flow value: not edited in place
            i += 1
        return None
    i = start
    while i < len(text) and text[i] != "\n":
        if text[i] == "#" and text[i - 1] in " \t":
            break
        if flow and text[i] in ",}]":
            break
        i += 1
    end = i
    while end > start and text[end - 1] in " \t":
        end -= 1
    return end if end > start else None


def _edit_in_place(text, doc, changes):
    """The text with each written value replaced in place, or None if one cannot be."""
    starts, pos = [0], 0
    for line in text.splitlines(keepends=True):
        pos += len(line)
        starts.append(pos)
    spans = []
    for parts, new in changes:
        node = _container(doc, parts)
        key = parts[-1]
        if node is None:
            return None
        if key not in node:
            span = _insertion(text, starts, doc, node, parts, key, new)
            if span is None:
                return None
            spans.append(span)
            continue
        try:
            line, col = node.lc.value(key)
        except (KeyError, AttributeError, TypeError):
            return None
        flow = bool(getattr(node, "fa", None) and node.fa.flow_style())
        begin = _offset(starts, line, col)
        end = _scalar_end(text, begin, flow)
        if end is None:
            return None
        if flow and any(c in new for c in ",{}#") and new[0] not in "['\"":
            return None  # would need quoting inside the flow mapping
        spans.append((begin, end, new))
    spans.sort()
    for (b1, e1, _), (b2, _e2, _) in zip(spans, spans[1:]):
        if b2 < e1:
            return None
    for begin, end, new in reversed(spans):
        text = text[:begin] + new + text[end:]
    return text


def _insertion(text, starts, doc, node, parts, key, new):
    """``(at, at, text)`` adding ``key: new`` to a mapping that lacks it, or None."""
    if not node:
        return None
    flow = bool(getattr(node, "fa", None) and node.fa.flow_style())
    if flow:
        parent, name = (doc, "time") if parts[0] == "time" else (doc["blocks"], parts[1])
        try:
            line, col = parent.lc.value(name)
        except (KeyError, AttributeError, TypeError):
            return None
        begin = _offset(starts, line, col)
        end = _scalar_end(text, begin, True)
        if end is None or text[begin] != "{":
            return None
        at = end - 1
        while at > begin and text[at - 1] in " \t":
            at -= 1
        if any(c in new for c in ",{}#") and new[0] not in "['\"":
            return None
        return at, at, f", {key}: {new}"
    last = list(node)[-1]
    try:
        kline, kcol = node.lc.key(last)
        vline, _vcol = node.lc.value(last)
    except (KeyError, AttributeError, TypeError):
        return None
    if vline != kline or kline + 1 >= len(starts) or not text[starts[kline]:starts[kline + 1]].endswith("\n"):
        return None
    at = starts[kline + 1]
    return at, at, " " * kcol + f"{key}: {new}\n"


def _round_trip():
    from ruamel.yaml import YAML
    yaml = YAML(typ="rt")
    yaml.preserve_quotes = True
    yaml.width = 4096
    yaml.indent(mapping=2, sequence=4, offset=2)
    return yaml


def _dump_edit(text, changes):
    """The text rewritten by a ruamel.yaml round trip with the changes applied."""
    yaml = _round_trip()
    doc = yaml.load(text)
    for parts, new in changes:
        node = _container(doc, parts)
        if node is None:  # no time mapping yet
            from ruamel.yaml.comments import CommentedMap
            node = doc["time"] = CommentedMap()
        node[parts[-1]] = yaml.load(new)
    out = io.StringIO()
    yaml.dump(doc, out)
    return out.getvalue()


def _expected(old_doc, changes):
    import copy
    from ..yamlio import load_text
    doc = copy.deepcopy(old_doc)
    for parts, new in changes:
        node = doc.setdefault("time", {}) if parts[0] == "time" else doc["blocks"][parts[1]]
        node[parts[-1]] = load_text(new)
    return doc


def _plain(obj):
    """Plain dicts and lists (simwire's LocDict/LocList compare with their line numbers aside)."""
    if isinstance(obj, dict):
        return {k: _plain(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_plain(v) for v in obj]
    return obj


def edited_text(text: str, overrides: dict) -> str:
    """The diagram text with the override values written in (see the module doc)."""
    from ..yamlio import load_text
    if not isinstance(overrides, dict) or not overrides:
        raise DiagramError("nothing to save: give overrides {\"block.param\": \"value\"}")
    changes = [(_split_key(k), value_text(v)) for k, v in overrides.items()]
    for _parts, new in changes:
        load_text(new)  # a value that is no YAML: its syntax error, before anything else
    old_doc = load_text(text)
    if not isinstance(old_doc, dict):
        raise DiagramError("the file is not a YAML mapping")
    yaml = _round_trip()
    try:
        doc = yaml.load(text)
    except Exception as exc:  # ruamel's own error types; the text already parsed above
        raise DiagramError(f"cannot read the file for editing: {exc}") from None
    want = _plain(_expected(old_doc, changes))
    for attempt in (lambda: _edit_in_place(text, doc, changes), lambda: _dump_edit(text, changes)):
        new_text = attempt()
        if new_text is None:
            continue
        try:
            got = _plain(load_text(new_text))
        except DiagramError:
            continue
        if got == want:
            return new_text
    raise DiagramError("cannot write these values into the file without changing something else")


def unified_diff(old: str, new: str, name: str) -> str:
    return "".join(difflib.unified_diff(old.splitlines(keepends=True), new.splitlines(keepends=True),
                                        fromfile=f"a/{name}", tofile=f"b/{name}"))


def write_atomic_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file renamed over it (mode kept)."""
    path = Path(path)
    mode = path.stat().st_mode & 0o7777 if path.exists() else None
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        if mode is not None:
            os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def save_overrides(path: Path, name: str, overrides: dict, confirm: bool = False) -> dict:
    """``{"diff"}`` (preview) or ``{"saved": True, "diff"}`` of writing ``overrides`` into ``path``."""
    with open(path, encoding="utf-8", newline="") as f:
        text = f.read()
    new_text = edited_text(text, overrides)
    diff = unified_diff(text, new_text, name)
    if not confirm:
        return {"diff": diff, "saved": False}
    if new_text != text:
        write_atomic_text(path, new_text)
    return {"diff": diff, "saved": True}
