"""The workbench's HTTP server (aiohttp): the page, the diagrams, runs, edits and analysis.

The HTTP API is described in the workbench's contract (``GET /api/...``, ``POST
/api/...``, JSON in and out; errors ``{"error": text}`` with 400 bad input, 403 no or
wrong token, 404 unknown or refused path, 409 conflict, 413 body over 1 MiB, 501 a
feature whose module is not installed).

Security
    The server binds 127.0.0.1 unless told otherwise.  Every request must carry the
    access token (query ``token=``, header ``X-Simwire-Token`` or the cookie
    ``simwire_token`` set, HttpOnly and SameSite=Strict, by ``GET /?token=...``),
    compared in constant time (:func:`hmac.compare_digest`).  Request bodies are bounded
    to :data:`MAX_BODY`.  Paths go through :func:`simwire.workbench.files.resolve` (inside
    FOLDER only, else 404).  Parameter values are YAML texts read with simwire's safe
    loader; expressions are simwire's own expression language: nothing is ``eval``'ed.
    Responses carry ``Referrer-Policy: no-referrer`` (the token is in the page's URL),
    ``X-Content-Type-Options: nosniff`` and ``X-Frame-Options: DENY``.
"""

from __future__ import annotations

import asyncio
import functools
import hmac
import importlib
import json
import re
import secrets
import sys
import threading
import webbrowser
from pathlib import Path

from aiohttp import web

from ..errors import DiagramError
from . import files
from ..results import json_value
from .runs import Run, Runs, dumps, parse_overrides

MAX_BODY = 1 << 20
TOKEN_COOKIE = "simwire_token"
TOKEN_HEADER = "X-Simwire-Token"
STATIC = Path(__file__).parent / "static"
FOLDER_KEY = web.AppKey("folder", Path)
TOKEN_KEY = web.AppKey("token", str)
RUNS_KEY = web.AppKey("runs", Runs)
SHIPPED_KEY = web.AppKey("shipped", bool)

PLACEHOLDER = """<!doctype html><html><head><meta charset="utf-8"><title>simwire workbench</title></head>
<body><h1>simwire workbench</h1><p>The page is not installed (runner/workbench/static/index.html);
the API answers under <code>/api/</code>.</p></body></html>"""


# ----------------------------------------------------------------------------- helpers
def _error(status, text, **extra):
    return web.json_response({"error": text, **extra}, status=status, dumps=dumps)


def _json(data, status=200):
    return web.json_response(data, status=status, dumps=dumps)


def _problem_dict(problem, folder=None) -> dict:
    where = problem.where
    text = str(problem)
    if folder is not None:  # the page's names, not the server's disk layout
        text = text.replace(str(Path(folder).resolve()) + "/", "")
    return {"message": problem.message, "text": text, "file": _shown(where.file, folder),
            "line": where.line, "block": where.block, "port": where.port}


def _shown(file, folder):
    if not file or folder is None:
        return file
    try:
        return files.display_path(folder, file)
    except (OSError, ValueError):
        return Path(file).name


def _diagram_error(exc: DiagramError, folder=None):
    text = str(exc)
    if folder is not None:  # the page's names, not the server's disk layout
        root = str(Path(folder).resolve())
        text = text.replace(root + "/", "")
    return _error(400, text, problems=[_problem_dict(p, folder) for p in exc.problems])


async def _body(request) -> dict:
    try:
        data = await request.json()
    except web.HTTPRequestEntityTooLarge:
        raise
    except (json.JSONDecodeError, UnicodeDecodeError, ValueError):
        raise _Bad("the request body must be JSON") from None
    if not isinstance(data, dict):
        raise _Bad("the request body must be a JSON object")
    return data


class _Bad(Exception):
    """400 with this text."""


async def _blocking(func, *args, **kwargs):
    loop = asyncio.get_running_loop()
    return await loop.run_in_executor(None, functools.partial(func, *args, **kwargs))


def _resolve(request, rel, **kw) -> Path:
    return files.resolve(request.app[FOLDER_KEY], rel, **kw)


def _display(request, rel, path) -> str:
    """The page's name of a resolved path: ``shipped:NAME`` as asked, else relative to FOLDER."""
    if isinstance(rel, str) and rel.startswith(files.SHIPPED):
        return rel
    return files.display_path(request.app[FOLDER_KEY], path)


def _token_of(request) -> str | None:
    return request.query.get("token") or request.headers.get(TOKEN_HEADER) or request.cookies.get(TOKEN_COOKIE)


def _same(a: str | None, b: str) -> bool:
    if not isinstance(a, str):
        return False
    return hmac.compare_digest(a.encode("utf-8", "surrogatepass"), b.encode("utf-8"))


# ----------------------------------------------------------------------------- middlewares
@web.middleware
async def _guard(request, handler):
    token = request.app[TOKEN_KEY]
    if not _same(_token_of(request), token):
        return _error(403, "forbidden: this workbench needs its access token (open the URL it printed)")
    if request.content_length is not None and request.content_length > MAX_BODY:
        return _error(413, f"request body over {MAX_BODY} bytes")
    try:
        response = await handler(request)
    except web.HTTPRequestEntityTooLarge:
        return _error(413, f"request body over {MAX_BODY} bytes")
    except files.PathRefused:
        return _error(404, "not found")
    except _Bad as exc:
        return _error(400, str(exc))
    except DiagramError as exc:
        return _diagram_error(exc, request.app[FOLDER_KEY])
    except web.HTTPException as exc:
        if exc.status >= 400:
            return _error(exc.status, exc.reason)
        raise
    except (ConnectionResetError, asyncio.CancelledError):
        raise
    except Exception as exc:  # noqa: BLE001 - a bug answers JSON too, the server goes on
        import logging
        logging.getLogger("simwire.workbench").exception("request %s failed", request.path)
        return _error(500, f"internal error: {type(exc).__name__}: {exc}")
    if response.prepared:  # a stream (server-sent events) set its headers itself
        return response
    response.headers.setdefault("Referrer-Policy", "no-referrer")
    response.headers.setdefault("X-Content-Type-Options", "nosniff")
    response.headers.setdefault("X-Frame-Options", "DENY")
    response.headers.setdefault("Cache-Control", "no-store")
    return response


# ----------------------------------------------------------------------------- page
async def index(request):
    page = STATIC / "index.html"
    response = web.FileResponse(page) if page.is_file() else web.Response(text=PLACEHOLDER,
                                                                           content_type="text/html")
    if request.query.get("token"):
        response.set_cookie(TOKEN_COOKIE, request.app[TOKEN_KEY], httponly=True, samesite="Strict", path="/")
    return response


async def static(request):
    path = files.resolve(STATIC, request.match_info["path"])
    return web.FileResponse(path)


# ----------------------------------------------------------------------------- diagrams
async def diagrams(request):
    folder = request.app[FOLDER_KEY]
    listed = await _blocking(files.list_diagrams, folder, request.app[SHIPPED_KEY])
    return _json({"folder": str(folder), "diagrams": listed})


def _text_of(value):
    if value is None:
        return None
    try:
        return files.value_text(value)
    except DiagramError:
        return json.dumps(json_value(value))


def _default(value):
    """A declared default as JSON; infinities and NaN as their YAML texts (``-inf``)."""
    import math
    if isinstance(value, float) and not math.isfinite(value):
        return "nan" if value != value else ("inf" if value > 0 else "-inf")
    return json_value(value)


def _first_paragraph(doc: str) -> str:
    return (doc or "").strip().split("\n\n", 1)[0].replace("\n", " ").strip()


def _port_list(blk, cls, direction, widths):
    names = (blk.input_names() if direction == "in" else blk.output_names()) if blk is not None else \
        [p.name for p in (cls.inputs if direction == "in" else cls.output_ports)]
    out = []
    for name in names:
        port = blk.port(name, direction) if blk is not None else None
        if port is None:
            declared = cls.inputs if direction == "in" else cls.output_ports
            port = next((p for p in declared if p.name == name), None)
        width = widths.get(name) if widths else None
        if width is None and port is not None and isinstance(port.width, int):
            width = port.width
        out.append({"name": name, "width": width, "unit": port.unit if port else None,
                    "doc": port.doc if port else ""})
    return out


def _block_entry(name, spec, cls, blk, folder, top_file):
    import inspect
    from ..block import REQUIRED
    doc = inspect.getdoc(cls) if cls is not None else ""
    params = []
    for prm in (cls.params if cls is not None else ()):
        required = prm.default is REQUIRED
        params.append({"name": prm.name, "kind": prm.kind, "unit": prm.unit,
                       "default": None if required else _default(prm.default), "required": required,
                       "choices": json_value(list(prm.choices)), "doc": prm.doc,
                       "value": _text_of(spec.values.get(prm.name)) if spec is not None else None})
    sub = None
    own = spec.where.file if spec is not None else None
    if own and top_file and Path(own).resolve() != Path(top_file).resolve():  # a sub-diagram's block
        sub = _shown(own, folder)
    return {"name": name, "type": spec.type if spec is not None else getattr(cls, "type_name", None),
            "kind": getattr(cls, "kind", None), "doc": _first_paragraph(doc),
            "summary": cls.summary() if cls is not None else "",
            "inputs": _port_list(blk, cls, "in", getattr(blk, "in_widths", None)) if cls is not None else [],
            "outputs": _port_list(blk, cls, "out", getattr(blk, "out_widths", None)) if cls is not None else [],
            "params": params, "line": spec.where.line if spec is not None else None, "subdiagram": sub,
            "unknown_type": cls is None}


_DRAW_LOCK = threading.Lock()
_BLOCK_GROUP = re.compile(r'<g id="block:([A-Za-z0-9_/]+)">')


def svg_with_ids(svg: str) -> str:
    """The drawing as inline SVG: the XML prolog dropped, and every block's group
    (``<g id="block:NAME">``, from the patch gid :func:`simwire.draw.draw` sets) also
    carrying ``data-block="NAME"`` and ``class="simwire-block"`` for the page's hit tests."""
    start = svg.find("<svg")
    svg = svg[start:] if start >= 0 else svg
    return _BLOCK_GROUP.sub(lambda m: f'<g id="block:{m[1]}" data-block="{m[1]}" class="simwire-block">', svg)


def _raw_blocks(path) -> dict:
    """``{name: spec-like}`` of the blocks a file writes (type, values, line), when the
    diagram as a whole does not load; {} when not even that can be read."""
    from types import SimpleNamespace
    from ..errors import Location
    from ..yamlio import load_file
    try:
        doc = load_file(Path(path))
    except DiagramError:
        return {}
    raw = doc.get("blocks") if isinstance(doc, dict) else None
    if not isinstance(raw, dict):
        return {}
    out = {}
    for name, body in raw.items():
        if isinstance(name, str) and isinstance(body, dict) and isinstance(body.get("type"), str):
            line = raw.line_of(name) if hasattr(raw, "line_of") else None
            out[name] = SimpleNamespace(type=body["type"].strip(), where=Location(str(path), line, name),
                                        values={k: v for k, v in body.items() if k != "type"})
    return out


def diagram_view(folder, path, display) -> dict:
    """What ``GET /api/diagram`` answers (blocking: loads, compiles, draws)."""
    from ..block import registry
    from ..compiler import compile as compile_model
    from ..diagram import load_diagram
    problems, warnings, diagram, model = [], [], None, None
    try:
        diagram = load_diagram(path)
    except DiagramError as exc:
        problems += exc.problems
    if diagram is not None:
        try:
            model = compile_model(diagram, warn=False)
            warnings = list(getattr(model, "warnings", []) or [])
        except DiagramError as exc:
            problems += exc.problems
    svg, boxes, size = None, {}, None
    if model is not None:
        try:
            from ..draw import layout, render
            lay = layout(model)
            with _DRAW_LOCK:  # matplotlib's rc_context (in save_figure) is process-global
                svg = svg_with_ids(render(lay, fmt="svg").decode("utf-8"))
            boxes = {n: {"x": b.x, "y": b.y, "w": b.w, "h": b.h} for n, b in lay.boxes.items()}
            size = {"width": lay.width, "height": lay.height}
        except (DiagramError, ValueError, RuntimeError) as exc:
            problems.append(DiagramError(f"cannot draw: {exc}").problems[0])
    types = registry()
    blocks = []
    if diagram is not None:
        instances = model.graph.blocks if model is not None else {}
        for name, spec in diagram.blocks.items():
            blocks.append(_block_entry(name, spec, types.get(spec.type), instances.get(name), folder, diagram.file))
    else:  # the file does not load: its blocks as written, for the inspector
        for name, spec in _raw_blocks(path).items():
            blocks.append(_block_entry(name, spec, types.get(spec.type), None, folder, str(path)))
    t = diagram.time if diagram is not None else None
    as_float = lambda v: None if v is None else float(v)  # noqa: E731
    return {"name": diagram.name if diagram else Path(path).stem, "path": display,
            "description": (diagram.description or "").strip() if diagram else "",
            "time": {"start": as_float(t.start), "stop": as_float(t.stop), "step": as_float(t.step),
                     "solver": t.solver} if t else None,
            "svg": svg, "boxes": boxes, "size": size, "blocks": blocks,
            "recorded": [r[0] for r in model.recorded] if model is not None else [],
            "problems": [{**_problem_dict(p, folder), "severity": "error"} for p in problems]
            + [{**_problem_dict(p, folder), "severity": "warning"} for p in warnings],
            "editable": not display.startswith(files.SHIPPED)}


async def diagram(request):
    rel = request.query.get("path", "")
    path = _resolve(request, rel)
    folder = request.app[FOLDER_KEY]
    view = await _blocking(diagram_view, folder, path, _display(request, rel, path))
    return _json(view)


# ----------------------------------------------------------------------------- runs
def _session(request):
    return request.app[RUNS_KEY].session("default")


async def run_start(request):
    data = await _body(request)
    folder = request.app[FOLDER_KEY]
    path = _resolve(request, data.get("path"))
    from .runs import text_list
    overrides = parse_overrides(data.get("overrides"))
    sweep = text_list(data.get("sweep"), "sweep")
    monte = text_list(data.get("monte_carlo"), "monte_carlo")
    seed = data.get("seed")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int) or seed < 0):
        raise _Bad("seed must be a whole number >= 0")
    # bad input answers 400 now, not as a failed run later
    await _blocking(_check_run, folder, path, overrides, sweep, monte)
    run = Run(folder, path, _display(request, data.get("path"), path), overrides, sweep, monte, seed)
    ahead = _session(request).submit(run)
    return _json({"run": run.id, "queued": ahead})


def _check_run(folder, path, overrides, sweep, monte=()):
    from ..compiler import compile_graph
    from ..diagram import load_diagram
    from ..sweep import parse_sweeps
    from .runs import check_file_overrides
    diagram = load_diagram(path, overrides=overrides)
    check_file_overrides(folder, diagram, overrides)
    batch = parse_sweeps(sweep) if sweep else None
    if monte:
        from ..montecarlo import monte_carlo_batch
        from ..sweep import Batch, combine
        batch = combine(batch or Batch(), monte_carlo_batch(monte, diagram, seed=0))
    compile_graph(diagram, batch=batch)


def _run_of(request) -> Run:
    run = request.app[RUNS_KEY].find(request.match_info["run"])
    if run is None:
        raise files.PathRefused("no such run")
    return run


async def run_state(request):
    return _json(_run_of(request).state())


async def run_stop(request):
    run = _run_of(request)
    run.stop_requested = True
    return _json({"stopping": True, "run": run.id})


async def run_events(request):
    run = _run_of(request)
    response = web.StreamResponse(headers={"Content-Type": "text/event-stream", "Cache-Control": "no-cache",
                                           "X-Accel-Buffering": "no", "Referrer-Policy": "no-referrer",
                                           "X-Content-Type-Options": "nosniff"})
    await response.prepare(request)
    q: asyncio.Queue = asyncio.Queue()
    replay = run.subscribe(asyncio.get_running_loop(), q)
    try:
        for name, text in replay:
            await response.write(f"event: {name}\ndata: {text}\n\n".encode())
        if replay and replay[-1][0] == "done":
            return response
        while True:
            try:
                name, text = await asyncio.wait_for(q.get(), timeout=15)
            except asyncio.TimeoutError:
                await response.write(b": keep-alive\n\n")
                continue
            await response.write(f"event: {name}\ndata: {text}\n\n".encode())
            if name == "done":
                break
    except (ConnectionResetError, asyncio.CancelledError):
        pass
    finally:
        run.unsubscribe(q)
    return response


# ----------------------------------------------------------------------------- editing
def _editable(request, rel) -> Path:
    path = _resolve(request, rel)
    if not files.inside(request.app[FOLDER_KEY], path):
        raise _Bad("shipped diagrams are read-only here: copy the file into the folder to edit it")
    return path


def _save(folder, path, display, overrides_raw, confirm):
    from ..compiler import compile_graph
    from ..diagram import load_diagram
    from .runs import check_file_overrides
    if not isinstance(overrides_raw, dict) or not overrides_raw:
        raise DiagramError("nothing to save: give overrides {\"block.param\": \"value\"}")
    for key in overrides_raw:
        if not isinstance(key, str) or "." not in key:
            raise DiagramError(f"'{key}': only block.param and time.KEY values can be saved")
    parsed = parse_overrides(overrides_raw)
    diagram = load_diagram(path, overrides=parsed)
    check_file_overrides(folder, diagram, parsed)
    compile_graph(diagram)  # unknown block/param or a bad value: 400
    return files.save_overrides(path, display, overrides_raw, confirm=bool(confirm))


async def save(request):
    data = await _body(request)
    path = _editable(request, data.get("path"))
    display = files.display_path(request.app[FOLDER_KEY], path)
    return _json(await _blocking(_save, request.app[FOLDER_KEY], path, display, data.get("overrides"),
                                 data.get("confirm") is True))


async def apply_gains(request):
    data = await _body(request)
    path = _editable(request, data.get("path"))
    gains = data.get("gains")
    if not isinstance(gains, dict) or not gains:
        raise _Bad("gains must be a mapping {\"pid.kp\": number}")
    texts = {}
    for key, value in gains.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise _Bad(f"gain {key}: expected a number")
        texts[key] = repr(float(value))
    display = files.display_path(request.app[FOLDER_KEY], path)
    return _json(await _blocking(_save, request.app[FOLDER_KEY], path, display, texts,
                                 data.get("confirm") is True))


# ----------------------------------------------------------------------------- analysis
def _analysis():
    """The analysis module, or None when it is not installed yet (routes answer 501)."""
    try:
        return importlib.import_module(f"{__package__}.analysis")
    except ImportError:
        return None


def _analysis_function(name):
    module = _analysis()
    func = getattr(module, name, None) if module is not None else None
    if func is None:
        raise web.HTTPNotImplemented(reason=f"the workbench's analysis ({name}) is not available")
    return func


def _analysis_call(request, data, name):
    """``(function, kwargs)`` of an analysis route: the body's fields the function takes,
    ``path`` resolved inside FOLDER and passed as ``diagram_path``, ``folder`` the FOLDER."""
    import inspect
    func = _analysis_function(name)
    params = inspect.signature(func).parameters
    takes_any = any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values())
    kwargs = {}
    for key, value in data.items():
        if key in ("path", "folder", "diagram_path") or not isinstance(key, str) or not key.isidentifier():
            continue
        if key in params or takes_any:
            kwargs[key] = value
    if data.get("path") and "diagram_path" in params:
        kwargs["diagram_path"] = str(_resolve(request, data["path"]))
    if "overrides" in params and kwargs.get("overrides") is None:
        kwargs["overrides"] = {}
    if kwargs.get("overrides"):
        parse_overrides(kwargs["overrides"])  # a bad override: 400 before any work
    if "folder" in params:
        kwargs["folder"] = request.app[FOLDER_KEY]
    missing = [n for n, p in params.items() if p.default is inspect.Parameter.empty
               and p.kind not in (inspect.Parameter.VAR_KEYWORD, inspect.Parameter.VAR_POSITIONAL)
               and n not in kwargs]
    if missing:
        shown = ["path" if n == "diagram_path" else n for n in missing]
        raise _Bad(f"missing {', '.join(shown)} in the request")
    return func, kwargs


def _checked_call(folder, func, kwargs):
    """``func(**kwargs)`` after refusing file overrides that leave ``folder``."""
    if kwargs.get("overrides") and kwargs.get("diagram_path"):
        from ..diagram import load_diagram
        from .runs import check_file_overrides
        parsed = parse_overrides(kwargs["overrides"])
        check_file_overrides(folder, load_diagram(kwargs["diagram_path"], overrides=parsed), parsed)
    return func(**kwargs)


def _analysis_route(name):
    async def handler(request):
        data = await _body(request)
        func, kwargs = _analysis_call(request, data, name)
        try:
            answer = await _blocking(_checked_call, request.app[FOLDER_KEY], func, kwargs)
        except DiagramError:
            raise
        except (TypeError, ValueError, ArithmeticError) as exc:  # a field of the wrong kind
            raise _Bad(f"{name}: {exc}") from None
        return _json(answer)
    handler.__name__ = name
    return handler


linearize = _analysis_route("linearize_view")
rlocus = _analysis_route("rlocus_view")
rlocus_point = _analysis_route("rlocus_point")
design = _analysis_route("design_view")
export_fmu = _analysis_route("export_fmu_action")
report = _analysis_route("report_action")


async def tune(request):
    data = await _body(request)
    folder = request.app[FOLDER_KEY]
    path = _resolve(request, data.get("path"))
    spec = _resolve(request, data.get("spec"))
    options = {}
    for key in ("iterations", "particles", "seed"):
        value = data.get(key)
        if value is not None:
            if isinstance(value, bool) or not isinstance(value, int) or value < (0 if key == "seed" else 1):
                raise _Bad(f"{key} must be a whole number >= {0 if key == 'seed' else 1}")
            options[key] = value
    optimizer = data.get("optimizer")
    if optimizer is not None:
        if optimizer not in ("pso", "de"):
            raise _Bad("optimizer must be pso or de")
        options["optimizer"] = optimizer
    from ..tune.spec import load_spec
    await _blocking(load_spec, spec)  # a bad spec: 400 now
    run = Run(folder, path, _display(request, data.get("path"), path), {}, kind="tune", spec=spec)
    run.tune_options = options
    ahead = _session(request).submit(run)
    return _json({"run": run.id, "queued": ahead})


async def not_found(request):
    return _error(404, "not found")


# ----------------------------------------------------------------------------- app
def make_app(folder, token, *, shipped=True) -> web.Application:
    """The workbench application over ``folder`` for the holder of ``token``."""
    if not isinstance(token, str) or len(token) < 8:
        raise ValueError("the access token must be a text of at least 8 characters")
    folder = Path(folder).resolve()
    if not folder.is_dir():
        raise DiagramError(f"{folder}: not a folder")
    app = web.Application(middlewares=[_guard], client_max_size=MAX_BODY)
    app[FOLDER_KEY] = folder
    app[TOKEN_KEY] = token
    app[SHIPPED_KEY] = bool(shipped)
    app[RUNS_KEY] = Runs(folder)
    app.router.add_get("/", index)
    app.router.add_get("/static/{path:.+}", static)
    app.router.add_get("/api/diagrams", diagrams)
    app.router.add_get("/api/diagram", diagram)
    app.router.add_post("/api/run", run_start)
    app.router.add_get("/api/run/{run}", run_state)
    app.router.add_get("/api/run/{run}/events", run_events)
    app.router.add_post("/api/run/{run}/stop", run_stop)
    app.router.add_post("/api/save", save)
    app.router.add_post("/api/apply-gains", apply_gains)
    app.router.add_post("/api/linearize", linearize)
    app.router.add_post("/api/rlocus", rlocus)
    app.router.add_post("/api/rlocus/point", rlocus_point)
    app.router.add_post("/api/design", design)
    app.router.add_post("/api/export-fmu", export_fmu)
    app.router.add_post("/api/report", report)
    app.router.add_post("/api/tune", tune)
    app.router.add_route("*", "/{tail:.*}", not_found)

    async def _close_runs(app):
        await _blocking(app[RUNS_KEY].close)
    app.on_shutdown.append(_close_runs)
    return app


def url_of(host, port, token) -> str:
    shown = f"[{host}]" if ":" in host else host
    return f"http://{shown}:{port}/?token={token}"


def warm_up() -> None:
    """Import what the first ``/api/diagram`` needs (matplotlib with the Agg backend,
    :mod:`simwire.draw`) and lay out and render one tiny diagram, so that the page's first
    drawing does not wait seconds for them (:func:`serve` runs it in a daemon thread once
    the server listens; a failure here only leaves the first drawing slower)."""
    try:
        import matplotlib
        matplotlib.use("Agg", force=False)
        import matplotlib.figure  # noqa: F401 - the import is the point
        from ..diagram import find_diagram, load_diagram
        from ..draw import layout, render
        lay = layout(load_diagram(find_diagram("motor_pid")))
        with _DRAW_LOCK:
            render(lay, fmt="svg")
    except Exception:  # noqa: BLE001 - best effort
        pass


def serve(folder=".", host="127.0.0.1", port=0, open_browser=True, token=None, *, shipped=True,
          ready=None) -> None:
    """Run the workbench until Ctrl-C: print its URL (with the token), open it in the browser.

    ``ready``: called with the URL once the server listens (tests).
    """
    token = token or secrets.token_urlsafe(24)
    app = make_app(folder, token, shipped=shipped)

    async def main():
        runner = web.AppRunner(app, handle_signals=False, access_log=None)
        await runner.setup()
        site = web.TCPSite(runner, host, port)
        await site.start()
        addresses = runner.addresses  # the bound (host, port, ...) of each socket: port 0 picked one
        bound = addresses[0][1] if addresses else port
        url = url_of(host, bound, token)
        print(f"simwire workbench: {url}", flush=True)
        print(f"  serving {app[FOLDER_KEY]} (Ctrl-C stops)", flush=True)
        if host not in ("127.0.0.1", "localhost", "::1"):
            print(f"simwire: warning: listening on {host}: anyone who can reach it and has the token "
                  f"can run diagrams and edit the files in the folder", file=sys.stderr, flush=True)
        if open_browser:
            try:
                webbrowser.open(url)
            except Exception:  # noqa: BLE001 - no browser is no error
                pass
        threading.Thread(target=warm_up, name="simwire-workbench-warm-up", daemon=True).start()
        if ready is not None:
            ready(url)
        stop = asyncio.Event()
        try:  # SIGTERM (a service manager, ``timeout``) stops as cleanly as Ctrl-C
            import signal
            asyncio.get_running_loop().add_signal_handler(signal.SIGTERM, stop.set)
        except (NotImplementedError, RuntimeError, ValueError, AttributeError):
            pass
        try:
            await stop.wait()
        finally:
            await runner.cleanup()

    try:
        asyncio.run(main())
    except KeyboardInterrupt:
        pass
    print("simwire workbench: stopped", flush=True)
