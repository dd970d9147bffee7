"""Drawings of block diagrams: a layered layout (compute) and its rendering (plot).

:func:`layout` turns a compiled diagram into geometry: one box per block with its input
ports on the left edge and its output ports on the right edge, and one orthogonal wire
per connection from an output port to an input port.  It follows the Sugiyama scheme:

1. feedback edges are the back edges of a depth-first search from the sources (so a
   loop ``ref -> err -> pid -> motor -> err`` is broken at ``motor -> err``, as a
   control engineer would draw it);
2. columns by longest-path layering of the remaining (acyclic) wiring graph (networkx),
   sources pulled next to what they drive, recorders pushed to the last column; wires
   spanning several columns pass through them on dummy nodes;
3. rows ordered by the barycentre heuristic (alternating sweeps, the ordering with the
   fewest crossings kept), blocks of one sub-diagram kept together;
4. vertical positions that straighten wires: per column a weighted least-squares fit to
   the neighbours' port heights under non-overlap constraints (an isotonic regression);
5. wires routed orthogonally on vertical tracks in the channels between columns, one
   track per signal (net) and channel, tracks ordered to minimize crossings; where no
   order keeps two signals off one stretch of line (wires trading rows in a cycle) a
   signal's track is split by a dogleg; feedback wires run back on lanes below all blocks.

:func:`draw` renders a layout with matplotlib (no graphviz needed) to SVG, PNG or PDF.
Layout coordinates are points (1/72 inch) with y growing downwards.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from pathlib import Path

import networkx as nx
import numpy as np

from .errors import DiagramError

# geometry, in points
NAME_FONT = 10.0
LABEL_FONT = 8.5
CHAR_EM = 0.62          # average glyph width of DejaVu Sans in em, with a little slack
BOLD_EM = 0.68
HEADER = 32.0           # block name and type lines
PORT_PITCH = 18.0
PAD = 7.0
MIN_BOX_W = 64.0
ROW_GAP = 26.0          # between boxes of one column
DUMMY_GAP = 12.0        # between a wire passing through a column and its neighbours
GROUP_GAP = 22.0        # extra gap where a sub-diagram begins or ends in a column
TRACK_PITCH = 9.0
MIN_CHANNEL = 46.0
LANE_GAP = 22.0         # first feedback lane below the lowest box
LANE_PITCH = 12.0
MARGIN = 18.0
GROUP_PAD = 9.0
GROUP_LABEL = 12.0
NEAR = 4.0              # horizontal wires closer than this would read as one line


@dataclass
class Box:
    """A block's box: top-left corner, size, and port positions (absolute points)."""

    name: str
    type: str
    kind: str
    role: str               # "block", "source" (no inputs) or "recorder"
    column: int
    x: float = 0.0
    y: float = 0.0
    w: float = 0.0
    h: float = 0.0
    inputs: dict = field(default_factory=dict)    # port -> (x, y) on the left edge
    outputs: dict = field(default_factory=dict)   # port -> (x, y) on the right edge
    unwired: set = field(default_factory=set)     # ("in"|"out", port) with no wire


@dataclass
class WirePath:
    """One connection drawn as a polyline from ``src`` (block, port) to ``dst``."""

    src: tuple
    dst: tuple
    points: list
    feedback: bool = False


@dataclass
class Group:
    """A dashed frame (one rectangle per column it spans) around a sub-diagram's blocks."""

    prefix: str
    rects: list


@dataclass
class Layout:
    """Geometry of a whole drawing; see :func:`layout`."""

    name: str
    boxes: dict
    wires: list
    groups: list
    junctions: list
    width: float
    height: float

    def port(self, block: str, port: str, direction: str = "in") -> tuple:
        """Absolute position of a port (``direction`` "in" or "out")."""
        box = self.boxes[block]
        return (box.inputs if direction == "in" else box.outputs)[port]


# ----------------------------------------------------------------------------- input
def _graph_of(obj, overrides=None):
    """``(name, blocks, drivers)`` from a path, Diagram, Model or CompiledGraph."""
    from .compiler import CompiledGraph, compile_graph
    from .diagram import Diagram, load_diagram
    name = ""
    if isinstance(obj, (str, Path)):
        obj = load_diagram(obj, overrides=overrides)
    if isinstance(obj, Diagram):
        name, obj = obj.name, compile_graph(obj)
    elif hasattr(obj, "graph") and hasattr(obj, "diagram"):  # a compiled Model
        name, obj = obj.diagram.name, obj.graph
    if not isinstance(obj, CompiledGraph):
        raise DiagramError(f"cannot draw a {type(obj).__name__}: expected a diagram file, a "
                           "Diagram, a compiled Model or a CompiledGraph")
    return name, obj.blocks, obj.drivers


def _text_w(text: str, size: float, em: float = CHAR_EM) -> float:
    return len(text) * size * em


def _make_box(name, blk, column) -> Box:
    ins, outs = blk.input_names(), blk.output_names()
    role = "recorder" if blk.records or blk.stops_run else ("source" if not ins else "block")
    in_w = max((_text_w(p, LABEL_FONT) for p in ins), default=0.0)
    out_w = max((_text_w(p, LABEL_FONT) for p in outs), default=0.0)
    w = max(_text_w(name, NAME_FONT, BOLD_EM), _text_w(blk.type_name, LABEL_FONT),
            in_w + out_w + 3 * PAD) + 2 * PAD
    n = max(len(ins), len(outs), 1)
    box = Box(name, blk.type_name, blk.kind, role, column, w=max(w, MIN_BOX_W),
              h=HEADER + n * PORT_PITCH + PAD / 2)
    area = n * PORT_PITCH
    box.inputs = {p: (0.0, HEADER + (k + 0.5) * area / len(ins)) for k, p in enumerate(ins)}
    box.outputs = {p: (box.w, HEADER + (k + 0.5) * area / len(outs)) for k, p in enumerate(outs)}
    return box


# ----------------------------------------------------------------------------- 1-2: graph
def feedback_edges(names, edges) -> set:
    """Back edges of a depth-first search started from the sources, in diagram order.

    Parameters
    ----------
    names : list of str
        Blocks in diagram order.
    edges : list of (src, dst)
        Block-level wiring.

    Returns
    -------
    set of (src, dst)
        Removing them leaves an acyclic graph.
    """
    plain = nx.DiGraph()
    plain.add_nodes_from(names)
    plain.add_edges_from(edges)
    roots = [n for n in names if plain.in_degree(n) == 0] + [n for n in names if plain.in_degree(n)]
    ordered = nx.DiGraph()
    ordered.add_nodes_from(roots)   # dfs starts from the nodes in insertion order
    ordered.add_edges_from(edges)
    on_stack, back = set(), set()
    for u, v, kind in nx.dfs_labeled_edges(ordered):
        if kind == "forward":
            on_stack.add(v)
        elif kind == "reverse":
            on_stack.discard(v)
        elif kind == "nontree" and v in on_stack:
            back.add((u, v))
    return back


def layer_blocks(names, edges, sinks=()) -> dict:
    """Longest-path columns of an acyclic graph; sources pulled right, ``sinks`` pushed last."""
    dag = nx.DiGraph()
    dag.add_nodes_from(names)
    dag.add_edges_from(edges)
    layer = {}
    for v in nx.topological_sort(dag):
        layer[v] = max((layer[u] + 1 for u in dag.predecessors(v)), default=0)
    for v in names:
        if dag.in_degree(v) == 0 and dag.out_degree(v) > 0:
            layer[v] = min(layer[s] for s in dag.successors(v)) - 1
    last = max(layer.values(), default=0)
    for v in sinks:
        layer[v] = last
    used = sorted(set(layer.values()))   # renumber so that no column is empty
    return {v: used.index(k) for v, k in layer.items()}


# ----------------------------------------------------------------------------- 3: ordering
def _crossings(segs, pos, gaps=None) -> int:
    """Edge crossings between adjacent columns (all, or the ``gaps`` l -> l+1 given)."""
    total = 0
    for l in (segs if gaps is None else gaps):
        here = [(pos[u] + fu, pos[v] + fv) for u, fu, v, fv in segs.get(l, ())]
        for (a1, b1), (a2, b2) in itertools.combinations(here, 2):
            total += (a1 - a2) * (b1 - b2) < 0
    return total


def _group_keys(nodes, bary):
    """Sort keys that keep the blocks of each sub-diagram prefix contiguous."""
    sums: dict = {}
    for node in nodes:
        for prefix in _prefixes(node):
            sums.setdefault(prefix, []).append(bary[node])
    means = {k: float(np.mean(v)) for k, v in sums.items()}
    return {node: tuple(means[p] for p in _prefixes(node)) + (bary[node],) for node in nodes}


def _prefixes(node):
    if not isinstance(node, str):
        return []
    parts = node.split("/")[:-1]
    return ["/".join(parts[:i + 1]) for i in range(len(parts))]


def order_rows(layers, segs, sweeps=8):
    """Barycentre ordering of every column; returns the ordering with fewest crossings."""
    pos = {n: i for col in layers for i, n in enumerate(col)}
    best, best_cross = [list(c) for c in layers], _crossings(segs, pos)
    for sweep in range(sweeps):
        down = sweep % 2 == 0
        span = range(1, len(layers)) if down else range(len(layers) - 2, -1, -1)
        for l in span:
            pulls: dict = {}
            for u, fu, v, fv in segs.get(l - 1 if down else l, ()):
                me, other = (v, pos[u] + fu) if down else (u, pos[v] + fv)
                pulls.setdefault(me, []).append(other)
            bary = {n: float(np.mean(pulls[n])) if n in pulls else float(pos[n]) for n in layers[l]}
            keys = _group_keys(layers[l], bary)
            layers[l] = sorted(layers[l], key=lambda n: keys[n])
            pos.update({n: i for i, n in enumerate(layers[l])})
        cross = _crossings(segs, pos)
        if cross < best_cross:
            best, best_cross = [list(c) for c in layers], cross
    return _transpose(best, segs)


def _transpose(layers, segs, rounds=4):
    """Swap neighbours in a column while that removes crossings (same sub-diagram only)."""
    pos = {n: i for col in layers for i, n in enumerate(col)}
    for _ in range(rounds):
        improved = False
        for l, col in enumerate(layers):
            for i in range(len(col) - 1):
                a, b = col[i], col[i + 1]
                if _prefixes(a) != _prefixes(b):
                    continue
                before = _crossings(segs, pos, (l - 1, l))
                pos[a], pos[b] = i + 1, i
                if _crossings(segs, pos, (l - 1, l)) < before:
                    col[i], col[i + 1] = b, a
                    improved = True
                else:
                    pos[a], pos[b] = i, i + 1
        if not improved:
            break
    return layers


# ----------------------------------------------------------------------------- 4: rows
def _separation(a, b, sizes):
    """Minimum distance from the top of ``a`` to the top of ``b`` directly below it."""
    gap = DUMMY_GAP if not (isinstance(a, str) and isinstance(b, str)) else ROW_GAP
    pa, pb = _prefixes(a), _prefixes(b)
    common = sum(1 for x, y in zip(pa, pb) if x == y)
    changed = (len(pa) - common) + (len(pb) - common)
    return sizes[a] + gap + GROUP_GAP * changed


def place_rows(layers, links, sizes, rounds=6):
    """Tops of every node: per column a fit to the neighbours' port heights.

    ``links`` are ``(u, u_offset, v, v_offset)`` between adjacent columns: the wire is
    straight when ``top[u] + u_offset == top[v] + v_offset``.  Each column solves
    ``min sum w (top - wanted)^2`` subject to the order and separations, which after
    subtracting the cumulative separations is an isotonic regression (scipy).
    """
    from scipy.optimize import isotonic_regression
    top = {}
    for col in layers:
        y = 0.0
        for a, b in zip(col, col[1:] + [None]):
            top[a] = y
            if b is not None:
                y += _separation(a, b, sizes)
    for r in range(2 * rounds + 1):
        forward = r % 2 == 0
        for l in (range(len(layers)) if forward else range(len(layers) - 1, -1, -1)):
            col = layers[l]
            wants = _wants(col, links, top, forward)
            offsets = np.cumsum([0.0] + [_separation(a, b, sizes) for a, b in zip(col, col[1:])])
            wanted = np.array([_wanted(wants[n], top[n]) for n in col])
            # a block straightening many wires all but overrules one straightening a few
            weights = np.array([max(sum(wants[n][1]), 1e-3) ** 3 for n in col])
            fit = isotonic_regression(wanted - offsets, weights=weights).x + offsets
            top.update(zip(col, _snap(col, fit, wants, np.diff(offsets), weights)))
    return top


def _wanted(wants, current):
    """Where a node wants to be: the median over its block-to-block wires (dummies only
    without them), so that it lines up exactly with most of its wires."""
    values, weights = np.asarray(wants[0]), np.asarray(wants[1])
    if not len(values):
        return current
    return float(np.median(values[weights >= weights.max()]))


def _wants(col, links, top, forward):
    """Per node of a column: (heights that straighten a wire, weights) from one side."""
    wants: dict = {n: ([], []) for n in col}
    for u, fu, v, fv in links:
        # block-to-block wires pull hardest: the main path runs straight and long wires
        # (through dummies) branch off it
        w = 1.0 if isinstance(u, str) and isinstance(v, str) else 1e-3
        if forward and v in wants and u not in wants:
            wants[v][0].append(top[u] + fu - fv), wants[v][1].append(w)
        elif not forward and u in wants and v not in wants:
            wants[u][0].append(top[v] + fv - fu), wants[u][1].append(w)
    return wants


def _snap(col, fit, wants, seps, weights, tol=6.0):
    """Move nodes the last few points onto a wire they nearly straighten (jogs look wrong).

    Lighter nodes (wires passing through, blocks with fewer wires) make way; a snap that
    would move a node as heavy as the one snapping is dropped.
    """
    fit = np.array(fit, float)
    for i, n in enumerate(col):
        for want in sorted(wants[n][0], key=lambda w: abs(w - fit[i])):
            if abs(want - fit[i]) >= tol:
                break
            trial = _push(fit, i, want, seps, weights)
            if trial is not None:
                fit = trial
                break
    return fit


def _push(fit, i, y, seps, weights):
    trial = fit.copy()
    trial[i] = y
    for j in range(i - 1, -1, -1):
        if trial[j] > trial[j + 1] - seps[j] + 1e-9:
            if weights[j] >= weights[i]:
                return None
            trial[j] = trial[j + 1] - seps[j]
    for j in range(i + 1, len(fit)):
        if trial[j] < trial[j - 1] + seps[j - 1] - 1e-9:
            if weights[j] >= weights[i]:
                return None
            trial[j] = trial[j - 1] + seps[j - 1]
    return trial


# ----------------------------------------------------------------------------- 5: wires
@dataclass
class _Track:
    lo: float = np.inf
    hi: float = -np.inf
    stubs: list = field(default_factory=list)   # (y, "L"|"R"): a horizontal leaving leftwards/rightwards
    feedback: bool = False                      # carries a feedback wire (never split)

    def add(self, y, side):
        self.lo, self.hi = min(self.lo, y), max(self.hi, y)
        self.stubs.append((y, side))


@dataclass(frozen=True)
class _Jog:
    """Key of the right half of a net's track split by a dogleg (see :func:`route_channel`)."""

    net: tuple


def _halves(a, b) -> bool:
    """Are track keys ``a`` and ``b`` the two halves of one net's split track?"""
    return _Jog(a) == b or _Jog(b) == a


def _track_cost(order, tracks) -> int:
    """Crossings in a channel for a left-to-right track order; overlaps count 100."""
    cost = 0
    for i, j in itertools.combinations(range(len(order)), 2):
        left, right = tracks[order[i]], tracks[order[j]]
        if _halves(order[i], order[j]):
            # the dogleg joining them runs rightwards from the first half to the second
            cost += 100 * isinstance(order[i], _Jog)
            continue
        cost += sum(right.lo < y < right.hi for y, s in left.stubs if s == "R")
        cost += sum(left.lo < y < left.hi for y, s in right.stubs if s == "L")
        # a wire leaving the right track leftwards on the height where one from the left
        # track leaves rightwards: two signals would share a stretch of line
        cost += 100 * sum(abs(a - b) < NEAR for a, sa in right.stubs if sa == "L"
                          for b, sb in left.stubs if sb == "R")
    return cost


def order_tracks(tracks: dict) -> list:
    """Left-to-right order of the vertical tracks in one channel, fewest crossings first.

    Exhaustive up to 6 tracks.  Beyond, a track whose wire arrives from the left at the
    height where another's leaves to the right goes left of it (so the two never share
    a stretch of line), ties broken by mean height; then neighbours are swapped while
    that lowers the cost.
    """
    keys = sorted(tracks, key=lambda k: (np.mean([y for y, _ in tracks[k].stubs]), str(k)))
    if len(keys) <= 6:
        return list(min(itertools.permutations(keys), key=lambda o: _track_cost(o, tracks)))
    rank = {k: i for i, k in enumerate(keys)}
    before = nx.DiGraph()
    before.add_nodes_from(keys)
    for a, b in itertools.permutations(keys, 2):
        if _halves(a, b):
            if isinstance(b, _Jog):
                before.add_edge(a, b)
        elif any(abs(ya - yb) < NEAR for ya, sa in tracks[a].stubs if sa == "L"
                 for yb, sb in tracks[b].stubs if sb == "R"):
            before.add_edge(a, b)
    if nx.is_directed_acyclic_graph(before):
        keys = list(nx.lexicographical_topological_sort(before, key=rank.get))
    cost = _track_cost(keys, tracks)
    improved = True
    while improved:
        improved = False
        for i in range(len(keys) - 1):
            trial = keys[:i] + [keys[i + 1], keys[i]] + keys[i + 2:]
            trial_cost = _track_cost(trial, tracks)
            if trial_cost < cost:
                keys, cost, improved = trial, trial_cost, True
    return keys


def route_channel(tracks: dict, passing=()) -> tuple:
    """Track order of one channel, with doglegs where no order keeps signals apart.

    When the nets' horizontals form a cycle (each arrives from the left at the height
    where the next one leaves to the right, as when one wire crosses a stack of wires
    that all shift by one row) every order makes two signals share a stretch of line.
    Channel routers break such a cycle with a dogleg: one net's vertical is split into
    two tracks joined by a short horizontal at a free height, which is tried net by net
    (the split with the lowest cost kept) until no overlap is left.

    Parameters
    ----------
    tracks : dict
        Net -> its :class:`_Track` in the channel.
    passing : sequence of float
        Heights of wires crossing the channel without a track (a dogleg avoids them).

    Returns
    -------
    order : list
        Left-to-right track keys: nets, and ``_Jog(net)`` for the right half of a split.
    doglegs : dict
        Split net -> height of its dogleg.
    """
    tracks, doglegs = dict(tracks), {}
    order = order_tracks(tracks)
    cost = _track_cost(order, tracks)
    while cost >= 100:
        trials = [_split(tracks, net, passing) for net in tracks
                  if not isinstance(net, _Jog) and net not in doglegs and not tracks[net].feedback]
        trials = [(order_tracks(t), t, net, y) for t, net, y in filter(None, trials)]
        scored = [(_track_cost(o, t), k) for k, (o, t, _, _) in enumerate(trials)]
        if not scored or min(scored)[0] >= cost:
            break
        cost, k = min(scored)
        order, tracks, net, y = trials[k]
        doglegs[net] = y
    return order, doglegs


def _split(tracks, net, passing):
    """``(tracks, net, y)`` with ``net`` split at the free height ``y``, or None.

    The left half keeps the horizontal arriving from the left, the right half those
    leaving to the right; ``y`` lies between them, as far as possible from every other
    horizontal in the channel.
    """
    old = tracks[net]
    lefts = {y for y, s in old.stubs if s == "L"}
    if len(lefts) != 1 or not any(s == "R" for _, s in old.stubs):
        return None
    others = sorted({y for k, t in tracks.items() if k != net for y, _ in t.stubs} | set(passing))
    lo, hi = old.lo, old.hi
    spots = [(a + b) / 2 for a, b in zip(others, others[1:]) if lo < (a + b) / 2 < hi]
    clear = lambda y: min((abs(y - o) for o in others), default=np.inf)
    spots = [y for y in spots if clear(y) >= NEAR and all(abs(y - l) >= NEAR for l in lefts)]
    if not spots:
        return None
    [a] = lefts
    y = max(spots, key=lambda y: (clear(y), -abs(y - a)))
    first, second = _Track(), _Track()
    first.add(a, "L"), first.add(y, "R"), second.add(y, "L")
    for b, s in old.stubs:
        if s == "R":
            second.add(b, "R")
    split = {k: v for k, v in tracks.items() if k != net}
    split[net], split[_Jog(net)] = first, second
    return split, net, y


def _lanes(feedback, layer_of):
    """Lane index of every feedback net: short loops nearest the blocks, disjoint ones shared."""
    spans = {}
    for (u, up), (v, _vp) in feedback:
        lo, hi = layer_of[v] - 1, layer_of[u]
        old = spans.get((u, up), (lo, hi))
        spans[(u, up)] = (min(lo, old[0]), max(hi, old[1]))
    lanes, taken = {}, []
    for net, (lo, hi) in sorted(spans.items(), key=lambda kv: (kv[1][1] - kv[1][0], kv[1])):
        k = 0
        while any(lane == k and not (hi < a or lo > b) for lane, (a, b) in taken):
            k += 1
        lanes[net] = k
        taken.append((k, (lo, hi)))
    return lanes


def _junctions(wires) -> list:
    """Points where the wires of one signal branch (drawn as dots)."""
    points = []
    for _net, group in itertools.groupby(sorted(wires, key=lambda w: w.src), key=lambda w: w.src):
        group = list(group)
        if len(group) < 2:
            continue
        vertices = {(round(x, 6), round(y, 6)) for w in group for x, y in w.points}
        graph = nx.Graph()
        for w in group:
            for a, b in zip(w.points, w.points[1:]):
                a, b = (round(a[0], 6), round(a[1], 6)), (round(b[0], 6), round(b[1], 6))
                on = sorted((p for p in vertices if _on_segment(p, a, b)),
                            key=lambda p: abs(p[0] - a[0]) + abs(p[1] - a[1]))
                nx.add_path(graph, on)
        points += [p for p, deg in graph.degree() if deg >= 3]
    return sorted(points)


def _on_segment(p, a, b, tol=0.5) -> bool:
    """Is ``p`` on segment ``ab`` (within ``tol``: "straight" wires may slant by less)?"""
    p, a, b = (np.asarray(q, float) for q in (p, a, b))
    d = b - a
    t = float(np.clip(np.dot(p - a, d) / max(np.dot(d, d), 1e-12), 0.0, 1.0))
    return float(np.linalg.norm(a + t * d - p)) < tol


def _simplify(points):
    """Drop repeated and collinear points of an orthogonal polyline."""
    out = [points[0]]
    for p in points[1:]:
        if abs(p[0] - out[-1][0]) < 1e-9 and abs(p[1] - out[-1][1]) < 1e-9:
            continue
        if len(out) >= 2:
            a, b = out[-2], out[-1]
            if (abs(a[0] - b[0]) < 1e-9 and abs(b[0] - p[0]) < 1e-9) or \
               (abs(a[1] - b[1]) < 1e-9 and abs(b[1] - p[1]) < 1e-9):
                out[-1] = p
                continue
        out.append(p)
    return out


# ----------------------------------------------------------------------------- assembly
def layout(diagram, overrides=None) -> Layout:
    """Compute the drawing of a diagram: boxes, ports, wires, sub-diagram frames.

    Parameters
    ----------
    diagram : str, Path, Diagram, Model or CompiledGraph
        A diagram file (or shipped diagram name), a loaded
        :class:`~simwire.diagram.Diagram`, a compiled :class:`~simwire.master.Model` or
        a :class:`~simwire.compiler.CompiledGraph`.
    overrides : dict, optional
        ``--set`` style overrides when ``diagram`` is a file.

    Returns
    -------
    Layout
        Coordinates in points, y downwards; every block once, every connection once.

    Raises
    ------
    DiagramError
        When the diagram does not load or compile.
    """
    name, blocks, drivers = _graph_of(diagram, overrides)
    conns = [(c.src, dst) for dst, c in drivers.items()]
    names = list(blocks)
    back = feedback_edges(names, [(s[0], d[0]) for s, d in conns])
    fb = [(s, d) for s, d in conns if (s[0], d[0]) in back]
    fwd = [(s, d) for s, d in conns if (s[0], d[0]) not in back]
    sinks = [n for n in names if not blocks[n].output_names()]
    layer_of = layer_blocks(names, [(s[0], d[0]) for s, d in fwd], sinks)
    boxes = {n: _make_box(n, blocks[n], layer_of[n]) for n in names}
    used = {("in",) + d for _, d in conns} | {("out",) + s for s, _ in conns}
    for n, box in boxes.items():
        box.unwired = {(d, p) for d, ports in (("in", box.inputs), ("out", box.outputs)) for p in ports
                       if (d, n, p) not in used}
    layers, chains = _columns(names, fwd, layer_of)
    links = _links(fwd, chains, boxes, layer_of)
    segs: dict = {}
    for u, fu, v, fv in links:
        segs.setdefault(_layer(u, layer_of), []).append((u, fu / 1e3, v, fv / 1e3))
    layers = order_rows(layers, segs)
    sizes = {n: (boxes[n].h if isinstance(n, str) else 0.0) for col in layers for n in col}
    top = place_rows(layers, links, sizes)
    framed = any("/" in n for n in names)
    shift = MARGIN + (GROUP_PAD + GROUP_LABEL if framed else 0.0) - min(top.values())
    top = {n: y + shift for n, y in top.items()}
    return _assemble(name, boxes, layers, top, fwd, fb, chains, layer_of)


def _layer(node, layer_of):
    return layer_of[node] if isinstance(node, str) else node[2]


def _columns(names, fwd, layer_of):
    """Nodes per column (blocks in diagram order, then dummies) and each wire's dummy chain."""
    n_cols = max(layer_of.values(), default=0) + 1
    layers = [[n for n in names if layer_of[n] == l] for l in range(n_cols)]
    chains = {}
    for src, dst in fwd:
        chain = [(src[0], src[1], l) for l in range(layer_of[src[0]] + 1, layer_of[dst[0]])]
        chains[(src, dst)] = chain
        for node in chain:
            if node not in layers[node[2]]:
                layers[node[2]].append(node)   # one dummy per signal and column: shared wires
    return layers, chains


def _links(fwd, chains, boxes, layer_of):
    """``(u, u_port_offset, v, v_port_offset)`` between adjacent columns, one per hop."""
    links = set()
    for src, dst in fwd:
        path = [src[0]] + chains[(src, dst)] + [dst[0]]
        for i, (u, v) in enumerate(zip(path, path[1:])):
            fu = boxes[u].outputs[src[1]][1] if i == 0 else 0.0
            fv = boxes[v].inputs[dst[1]][1] if v == dst[0] else 0.0
            links.add((u, fu, v, fv))
    return sorted(links, key=str)


def _assemble(name, boxes, layers, top, fwd, fb, chains, layer_of):
    for n, box in boxes.items():
        box.y = top[n]
    # wires passing through columns (dummies) may run below the lowest box
    bottom = max([b.y + b.h for b in boxes.values()] + [y for n, y in top.items() if not isinstance(n, str)])
    lane_y = {net: bottom + LANE_GAP + k * LANE_PITCH for net, k in _lanes(fb, layer_of).items()}
    hops = {(s, d): [_port_y(boxes[s[0]], "out", s[1])] + [top[c] for c in chains[(s, d)]] +
            [_port_y(boxes[d[0]], "in", d[1])] for s, d in fwd}
    channels, passing = _channel_tracks(hops, fb, boxes, lane_y, layer_of)
    track_x, doglegs, col_x, width = _columns_x(boxes, layers, channels, passing)
    for box in boxes.values():
        _place_box(box, *col_x[box.column])
    wires = [_forward_wire(s, d, hops[(s, d)], boxes, (track_x, doglegs), layer_of) for s, d in fwd]
    wires += [_feedback_wire(s, d, boxes, track_x, lane_y[s], layer_of) for s, d in fb]
    groups = _groups(boxes)
    height = max([bottom] + list(lane_y.values()) +
                 [y + h for g in groups for _, y, _, h in g.rects]) + MARGIN
    return Layout(name, boxes, wires, groups, _junctions(wires), width, height)


def _port_y(box, direction, port):
    """Height of a port while the box's ports still hold offsets from its top."""
    return box.y + (box.inputs if direction == "in" else box.outputs)[port][1]


def _channel_tracks(hops, fb, boxes, lane_y, layer_of):
    """channel c (right of column c) -> signal -> its vertical track there; and channel
    -> heights of the wires crossing it straight."""
    channels: dict = {}
    passing: dict = {}
    track = lambda c, net: channels.setdefault(c, {}).setdefault(net, _Track())
    for (src, _dst), ys in hops.items():
        for c, (a, b) in enumerate(zip(ys, ys[1:]), start=layer_of[src[0]]):
            if abs(a - b) > 1e-3:  # any visible jog gets its vertical segment
                track(c, src).add(a, "L"), track(c, src).add(b, "R")
            else:
                passing.setdefault(c, []).append(a)
    for src, dst in fb:
        out_track, in_track = track(layer_of[src[0]], src), track(layer_of[dst[0]] - 1, src)
        out_track.add(_port_y(boxes[src[0]], "out", src[1]), "L"), out_track.add(lane_y[src], "L")
        in_track.add(lane_y[src], "R"), in_track.add(_port_y(boxes[dst[0]], "in", dst[1]), "R")
        out_track.feedback = in_track.feedback = True
    return channels, passing


def _place_box(box, column_x, column_w):
    """Centre the box in its column; ports become absolute positions on its edges."""
    box.x = column_x + (column_w - box.w) / 2
    box.inputs = {p: (box.x, box.y + off) for p, (_, off) in box.inputs.items()}
    box.outputs = {p: (box.x + box.w, box.y + off) for p, (_, off) in box.outputs.items()}


def _forward_wire(src, dst, ys, boxes, tracks, layer_of):
    """Along the hops' heights ``ys``, jogging on the net's track in each channel (or on
    its two tracks and the dogleg between them, where the channel split it)."""
    track_x, doglegs = tracks
    points = [boxes[src[0]].outputs[src[1]]]
    for c, (a, b) in enumerate(zip(ys, ys[1:]), start=layer_of[src[0]]):
        if abs(a - b) <= 1e-3:  # straight on (any visible jog gets its vertical segment)
            continue
        x = track_x[(c, src)]
        if (c, src) in doglegs:
            y, x2 = doglegs[(c, src)], track_x[(c, _Jog(src))]
            points += [(x, a), (x, y), (x2, y), (x2, b)]
        else:
            points += [(x, a), (x, b)]
    points.append(boxes[dst[0]].inputs[dst[1]])
    return WirePath(src, dst, _simplify(points))


def _feedback_wire(src, dst, boxes, track_x, lane, layer_of):
    """Out to the right, down to the lane below the blocks, back left, up into the port."""
    a, b = boxes[src[0]].outputs[src[1]], boxes[dst[0]].inputs[dst[1]]
    xo, xi = track_x[(layer_of[src[0]], src)], track_x[(layer_of[dst[0]] - 1, src)]
    points = [a, (xo, a[1]), (xo, lane), (xi, lane), (xi, b[1]), b]
    return WirePath(src, dst, _simplify(points), feedback=True)


def _columns_x(boxes, layers, channels, passing):
    """x of every track, the doglegs ``(channel, net) -> y``, ``col_x[c] = (left, width)``
    of every column, and the total width."""
    col_w = [max([boxes[n].w for n in col if isinstance(n, str)] + [0.0]) for col in layers]
    track_x, doglegs, col_x = {}, {}, []
    x = MARGIN
    for c in range(-1, len(layers)):
        order, jogs = route_channel(channels.get(c, {}), passing.get(c, ()))
        doglegs.update({(c, net): y for net, y in jogs.items()})
        inner = c not in (-1, len(layers) - 1)
        ch_w = max(MIN_CHANNEL if inner else 0.0, (len(order) + 1) * TRACK_PITCH)
        for i, net in enumerate(order):
            track_x[(c, net)] = x + (ch_w - (len(order) - 1) * TRACK_PITCH) / 2 + i * TRACK_PITCH
        x += ch_w
        if c + 1 < len(layers):
            col_x.append((x, col_w[c + 1]))
            x += col_w[c + 1]
    return track_x, doglegs, col_x, x + MARGIN


def _groups(boxes) -> list:
    """One frame per sub-diagram prefix: a rectangle per column, around its blocks only."""
    members: dict = {}
    for n, box in boxes.items():
        for prefix in _prefixes(n):
            members.setdefault(prefix, []).append(box)
    groups = []
    for prefix, inside in sorted(members.items()):
        depth_below = max(len(_prefixes(b.name)) for b in inside) - len(_prefixes(prefix + "/x"))
        pad = GROUP_PAD * (1 + 0.6 * depth_below)
        whole = _frame(inside, pad)
        others = [b for b in boxes.values() if b not in inside]
        if not any(_overlaps(whole, b) for b in others):
            groups.append(Group(prefix, [whole]))
            continue
        rects = []
        for column in sorted({b.column for b in inside}):
            rects.append(_frame([b for b in inside if b.column == column], pad))
        groups.append(Group(prefix, rects))
    return groups


def _frame(boxes, pad):
    x0, x1 = min(b.x for b in boxes) - pad, max(b.x + b.w for b in boxes) + pad
    y0, y1 = min(b.y for b in boxes) - pad - GROUP_LABEL, max(b.y + b.h for b in boxes) + pad
    return (x0, y0, x1 - x0, y1 - y0)


def _overlaps(rect, box):
    x, y, w, h = rect
    return box.x < x + w and box.x + box.w > x and box.y < y + h and box.y + box.h > y


# ----------------------------------------------------------------------------- plot
FILL = {"block": "#ffffff", "source": "#eef6ee", "recorder": "#e8f0fb"}
DISCRETE_FILL = "#fdf3e1"
EDGE = "#2b2b2b"
WIRE = "#1f3b57"
FEEDBACK = "#8c2d2d"


def draw(diagram, file=None, fmt=None, *, overrides=None, title=None, dpi=150):
    """Render a diagram drawing with matplotlib.

    Parameters
    ----------
    diagram : Layout, str, Path, Diagram, Model or CompiledGraph
        A layout from :func:`layout`, or anything :func:`layout` accepts.
    file : str, Path or binary file object, optional
        Where to save the drawing; nothing is saved without it.
    fmt : {"svg", "png", "pdf"}, optional
        Output format; default from the file's suffix, else ``svg``.
    overrides : dict, optional
        ``--set`` style overrides when ``diagram`` is a file.
    title : str, optional
        A title above the drawing.
    dpi : int
        Resolution of PNG output (the drawing is sized in points, so text stays legible).

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib
    fmt = _format(file, fmt)
    if file is not None:
        matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure
    lay = diagram if isinstance(diagram, Layout) else layout(diagram, overrides)
    head = 26.0 if title else 0.0
    fig = Figure(figsize=(lay.width / 72, (lay.height + head) / 72))
    ax = fig.add_axes((0, 0, 1, 1))
    ax.set_xlim(0, lay.width)
    ax.set_ylim(lay.height, -head)
    ax.set_axis_off()
    if title:
        _text(ax, lay.width / 2, -head / 2 + 4, title, size=12, weight="bold", ha="center")
    for group in lay.groups:
        _draw_group(ax, group)
    for wire in lay.wires:
        _draw_wire(ax, wire)
    for x, y in lay.junctions:
        ax.plot([x], [y], "o", ms=3.6, color=WIRE, zorder=4)
    for box in lay.boxes.values():
        _draw_box(ax, box)
    if file is not None:
        save_figure(fig, file, fmt, dpi)
    return fig


def save_figure(fig, file, fmt, dpi=150) -> None:
    """Save a figure reproducibly: SVG text stays text (searchable), no timestamps."""
    import matplotlib
    meta = {"svg": {"Date": None}, "pdf": {"CreationDate": None}}.get(fmt, {})
    with matplotlib.rc_context({"svg.fonttype": "none", "svg.hashsalt": "simwire"}):
        fig.savefig(file, format=fmt, dpi=dpi, metadata=meta)


def render(diagram, fmt="svg", **options) -> bytes:
    """The drawing as SVG/PNG/PDF bytes (see :func:`draw` for the options)."""
    import io
    buffer = io.BytesIO()
    draw(diagram, file=buffer, fmt=fmt, **options)
    return buffer.getvalue()


def _format(file, fmt):
    if fmt is None:
        suffix = Path(file).suffix.lower().lstrip(".") if isinstance(file, (str, Path)) else ""
        fmt = suffix or "svg"
    fmt = fmt.lower()
    if fmt not in ("svg", "png", "pdf"):
        raise DiagramError(f"cannot draw to format '{fmt}': use svg, png or pdf")
    return fmt


def _text(ax, x, y, text, size=LABEL_FONT, **kw):
    kw.setdefault("va", "center")
    return ax.text(x, y, text, fontsize=size, parse_math=False, zorder=6, **kw)


def _draw_box(ax, box):
    from matplotlib.patches import FancyBboxPatch, Polygon, Rectangle
    fill = DISCRETE_FILL if box.kind == "discrete" else FILL[box.role]
    if box.role == "recorder":
        patch = FancyBboxPatch((box.x, box.y), box.w, box.h, boxstyle="round,pad=0,rounding_size=9",
                               fc=fill, ec=EDGE, lw=1.3, zorder=5)
        _scope_icon(ax, box)
    else:
        patch = Rectangle((box.x, box.y), box.w, box.h, fc=fill, ec=EDGE, lw=1.3, zorder=5)
    patch.set_gid(f"block:{box.name}")
    ax.add_patch(patch)
    cx = box.x + box.w / 2
    _text(ax, cx, box.y + 11, box.name, size=NAME_FONT, weight="bold", ha="center")
    _text(ax, cx, box.y + 24, box.type, style="italic", color="#555555", ha="center")
    ax.plot([box.x + 4, box.x + box.w - 4], [box.y + HEADER - 2] * 2, color="#cccccc", lw=0.6, zorder=6)
    grey = lambda d, p: "#9a9a9a" if (d, p) in box.unwired else "#111111"
    for port, (x, y) in box.inputs.items():
        _text(ax, x + PAD, y, port, ha="left", color=grey("in", port))
    for port, (x, y) in box.outputs.items():
        _text(ax, x - PAD, y, port, ha="right", color=grey("out", port))
        ax.add_patch(Polygon([(x, y - 3.5), (x + 5, y), (x, y + 3.5)], closed=True, fc=EDGE, ec=EDGE,
                             lw=0.5, zorder=6))


def _scope_icon(ax, box):
    """A small screen with a trace in the recorder's corner, like Simulink's Scope."""
    from matplotlib.patches import Rectangle
    x0, y0 = box.x + box.w - 22, box.y + 4
    ax.add_patch(Rectangle((x0, y0), 16, 11, fc="#ffffff", ec="#4a6fa5", lw=0.8, zorder=6))
    xs = np.linspace(0, 1, 20)
    ax.plot(x0 + 2 + 12 * xs, y0 + 5.5 - 3.5 * np.sin(2 * np.pi * xs), color="#4a6fa5", lw=0.8, zorder=7)


def _draw_wire(ax, wire):
    from matplotlib.patches import Polygon
    color = FEEDBACK if wire.feedback else WIRE
    xs, ys = zip(*wire.points)
    # feedback below forward wires: where one signal branches, its shared stub reads as
    # a forward wire and only the branch going back is coloured
    line, = ax.plot(xs, ys, color=color, lw=1.2, solid_joinstyle="miter", zorder=2 if wire.feedback else 3)
    line.set_gid(f"wire:{wire.src[0]}.{wire.src[1]}->{wire.dst[0]}.{wire.dst[1]}")
    x, y = wire.points[-1]
    ax.add_patch(Polygon([(x - 7, y - 3.5), (x, y), (x - 7, y + 3.5)], closed=True, fc=color, ec=color,
                         lw=0.5, zorder=6))


def _draw_group(ax, group):
    from matplotlib.patches import Rectangle
    for i, (x, y, w, h) in enumerate(group.rects):
        ax.add_patch(Rectangle((x, y), w, h, fc="#f7f7f7", ec="#888888", lw=0.9, ls=(0, (4, 3)), zorder=1))
        if i == 0:
            _text(ax, x + 5, y + GROUP_LABEL / 2 + 2, group.prefix, size=8, color="#666666",
                  style="italic", ha="left")
