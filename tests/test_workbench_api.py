"""The workbench's HTTP API (simwire.workbench.server) against the CLI and the library.

Every test starts the aiohttp application in-process (aiohttp.test_utils, no pytest
plugin) over a temporary FOLDER and compares what the API answers with an independent
computation: ``simwire.simulate``, ``simwire run`` (in-process ``simwire.cli.main``),
the block classes' declarations, simwire.analysis.stepinfo, the file's own bytes.
"""

from __future__ import annotations

import asyncio
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("aiohttp", reason="the workbench needs aiohttp: pip install 'simwire[workbench]'")
pytest.importorskip("ruamel.yaml", reason="the workbench needs ruamel.yaml: pip install 'simwire[workbench]'")

from aiohttp.test_utils import TestClient, TestServer  # noqa: E402

from simwire.workbench import server as wb  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
MOTOR_PID = REPO / "diagrams" / "motor_pid.yaml"
TOKEN = "test-token-0123456789"
H = {"X-Simwire-Token": TOKEN}


def _client(folder, **kw):
    return TestClient(TestServer(wb.make_app(folder, TOKEN, **kw)))


def _run(coro_fn, folder, **kw):
    """Run ``coro_fn(client)`` against a fresh workbench over ``folder``."""
    async def main():
        async with _client(folder, **kw) as client:
            return await coro_fn(client)
    return asyncio.run(main())


async def _events(client, run_id, on_event=None, timeout=120):
    """Every ``(name, data)`` server-sent event of a run until ``done``."""
    response = await client.get(f"/api/run/{run_id}/events", headers=H, timeout=timeout)
    assert response.status == 200
    assert response.headers["Content-Type"].startswith("text/event-stream")
    events, name = [], None

    async def lines():  # not ``async for raw in response.content``: its lines stop at 512 KiB
        buffer = b""
        async for chunk in response.content.iter_any():
            buffer += chunk
            *done, buffer = buffer.split(b"\n")
            for raw in done:
                yield raw
        if buffer:
            yield buffer

    async for raw in lines():
        line = raw.decode().rstrip("\r")
        if line.startswith("event: "):
            name = line[len("event: "):]
        elif line.startswith("data: "):
            events.append((name, json.loads(line[len("data: "):])))
            if on_event is not None:
                await on_event(name, events[-1][1])
    return events


@pytest.fixture
def folder(tmp_path):
    root = tmp_path / "work"
    root.mkdir()
    shutil.copy(MOTOR_PID, root / "motor_pid.yaml")
    return root


def _python_engine_copy(folder, name="slow.yaml"):
    """motor_pid on the Python engine: ~20 000 steps/s, slow enough to stop or queue behind."""
    text = MOTOR_PID.read_text().replace("time: {stop: 5, step: 1e-4, solver: rk4}",
                                         "time: {stop: 5, step: 1e-4, solver: rk4}\noptions: {engine: python}")
    assert "engine: python" in text
    (folder / name).write_text(text)
    return name


def _cli_run(tmp_path, *extra):
    """``simwire run motor_pid -o DIR ...`` in-process; its results folder."""
    from simwire.cli import main
    out = tmp_path / ("cli" + "_".join(e.replace("=", "_").replace(".", "_") for e in extra))
    args = ["run", str(MOTOR_PID), "-o", str(out), "--quiet"]
    for e in extra:
        args += ["--set", e]
    assert main(args) == 0
    return out


# ----------------------------------------------------------------------------- security
def test_token_is_required_in_every_form(folder):
    async def go(c):
        got = {}
        got["none"] = await c.get("/api/diagrams")
        got["wrong query"] = await c.get("/api/diagrams", params={"token": TOKEN + "x"})
        got["wrong header"] = await c.get("/api/diagrams", headers={"X-Simwire-Token": "nope-nope-nope"})
        got["wrong cookie"] = await c.get("/api/diagrams", headers={"Cookie": "simwire_token=" + TOKEN[:-1]})
        got["prefix"] = await c.get("/api/diagrams", params={"token": TOKEN[:8]})
        got["page"] = await c.get("/")
        got["static"] = await c.get("/static/vendor/uPlot.min.css")
        got["post"] = await c.post("/api/save", json={"path": "motor_pid.yaml", "overrides": {"pid.kp": "1"}})
        refused = {k: (r.status, (await r.json())["error"]) for k, r in got.items()}
        ok_query = await c.get("/api/diagrams", params={"token": TOKEN})
        ok_header = await c.get("/api/diagrams", headers=H)
        ok_cookie = await c.get("/api/diagrams", headers={"Cookie": f"simwire_token={TOKEN}"})
        page = await c.get("/", params={"token": TOKEN})
        return refused, [ok_query.status, ok_header.status, ok_cookie.status], page.status, \
            page.headers.getall("Set-Cookie", [])

    refused, ok, page_status, cookies = _run(go, folder)
    for what, (status, error) in refused.items():
        assert status == 403, what
        assert "token" in error, what
    assert ok == [200, 200, 200]
    assert page_status == 200
    assert len(cookies) == 1
    cookie = cookies[0]
    assert cookie.startswith(f"simwire_token={TOKEN};")
    assert "HttpOnly" in cookie and "SameSite=Strict" in cookie
    # the file was not touched by the refused save
    assert (folder / "motor_pid.yaml").read_bytes() == MOTOR_PID.read_bytes()


def test_paths_outside_the_folder_are_404(folder, tmp_path):
    outside = tmp_path / "outside.yaml"
    shutil.copy(MOTOR_PID, outside)
    (folder / "sub").mkdir()
    os.symlink(outside, folder / "sub" / "escape.yaml")
    os.symlink(folder / "motor_pid.yaml", folder / "sub" / "inside.yaml")  # a symlink that stays inside

    async def go(c):
        codes = {}
        for rel in ["../outside.yaml", "sub/../../outside.yaml", str(outside), "/etc/passwd",
                    "sub/escape.yaml", "nonexistent.yaml", "shipped:../motor_pid", "shipped:nope"]:
            r = await c.get("/api/diagram", params={"path": rel}, headers=H)
            codes[("diagram", rel)] = r.status
            r = await c.post("/api/save", json={"path": rel, "overrides": {"pid.kp": "1"}, "confirm": True},
                             headers=H)
            codes[("save", rel)] = r.status
            r = await c.post("/api/run", json={"path": rel}, headers=H)
            codes[("run", rel)] = r.status
        for url in ["/static/%2e%2e/server.py", "/static/..%2fserver.py", "/api/nothing"]:
            r = await c.get(url, headers=H)
            codes[("get", url)] = r.status
        good = await c.get("/api/diagram", params={"path": "sub/inside.yaml"}, headers=H)
        return codes, good.status

    codes, good = _run(go, folder)
    assert {k: v for k, v in codes.items() if v != 404} == {}
    assert good == 200
    assert outside.read_bytes() == MOTOR_PID.read_bytes()  # the save through the symlink did not write


def test_body_over_one_mebibyte_is_413(folder):
    async def go(c):
        big = json.dumps({"path": "motor_pid.yaml", "overrides": {"pid.kp": "1" * (2 << 20)}})
        r = await c.post("/api/save", data=big, headers={**H, "Content-Type": "application/json"})
        small = await c.post("/api/save", json={"path": "motor_pid.yaml", "overrides": {"pid.kp": "2"}},
                             headers=H)
        return r.status, (await r.json())["error"], small.status

    status, error, small = _run(go, folder)
    assert status == 413
    assert "1048576" in error
    assert small == 200


# ----------------------------------------------------------------------------- diagrams
def test_diagrams_lists_the_folder_and_the_shipped(folder):
    from simwire.diagram import shipped_diagrams
    (folder / "nested").mkdir()
    shutil.copy(MOTOR_PID, folder / "nested" / "copy.yaml")
    (folder / "notes.yaml").write_text("just: [a, list]\n")
    (folder / "out").mkdir()
    shutil.copy(MOTOR_PID, folder / "out" / "result_copy.yaml")  # results folders are not listed

    async def go(c):
        r = await c.get("/api/diagrams", headers=H)
        return r.status, await r.json()

    status, data = _run(go, folder)
    assert status == 200
    assert Path(data["folder"]) == folder.resolve()
    mine = [d["path"] for d in data["diagrams"] if d["source"] == "folder"]
    assert mine == ["motor_pid.yaml", "nested/copy.yaml"]
    shipped = [d["path"] for d in data["diagrams"] if d["source"] == "shipped"]
    assert shipped == [f"shipped:{n}" for n in shipped_diagrams()]
    assert "shipped:motor_pid" in shipped


def test_diagram_view_has_block_ids_and_declared_params(folder):
    from simwire.block import REQUIRED, registry

    async def go(c):
        r = await c.get("/api/diagram", params={"path": "motor_pid.yaml"}, headers=H)
        return r.status, await r.json()

    status, view = _run(go, folder)
    assert status == 200
    assert view["name"] == "motor_pid" and view["path"] == "motor_pid.yaml"
    assert view["time"] == {"start": 0.0, "stop": 5.0, "step": 1e-4, "solver": "rk4"}
    assert view["problems"] == []
    assert view["svg"].startswith("<svg")
    for name in ("ref", "err", "pid", "motor", "rec"):
        assert f'data-block="{name}"' in view["svg"]
    assert [b["name"] for b in view["blocks"]] == ["ref", "err", "pid", "motor", "rec"]
    assert view["recorded"] == ["rec.reference", "rec.voltage", "rec.angle", "rec.current"]
    pid = next(b for b in view["blocks"] if b["name"] == "pid")
    cls = registry()["control.pid"]
    assert pid["type"] == "control.pid" and pid["kind"] == cls.kind
    assert [p["name"] for p in pid["params"]] == [p.name for p in cls.params]
    for got, prm in zip(pid["params"], cls.params):
        assert got["unit"] == prm.unit, prm.name
        assert got["kind"] == prm.kind, prm.name
        want = None if prm.default is REQUIRED else prm.default
        if isinstance(want, float) and np.isinf(want):  # JSON has no infinity: its YAML text
            want = "inf" if want > 0 else "-inf"
        assert got["default"] == want, prm.name
        assert got["doc"] == prm.doc
    values = {p["name"]: p["value"] for p in pid["params"]}
    assert values["kp"] == "Kp" and values["N"] == "1000" and values["u_max"] is None
    motor = next(b for b in view["blocks"] if b["name"] == "motor")
    mcls = registry()["motor.dc"]
    assert [p["name"] for p in motor["outputs"]] == [p.name for p in mcls.output_ports]
    assert [p["unit"] for p in motor["outputs"]] == [p.unit for p in mcls.output_ports]


def test_diagram_view_reports_problems_with_lines(folder):
    text = MOTOR_PID.read_text().replace("kd: Kd, N: 1000}", "kd: Kd, N: 1000, kq: 3}")
    (folder / "bad.yaml").write_text(text)
    line = 1 + text.splitlines().index(next(t for t in text.splitlines() if "kq: 3" in t))

    (folder / "worse.yaml").write_text(MOTOR_PID.read_text().replace("time: {stop: 5,", "time: {stop: oops,"))

    async def go(c):
        r = await c.get("/api/diagram", params={"path": "bad.yaml"}, headers=H)
        worse = await c.get("/api/diagram", params={"path": "worse.yaml"}, headers=H)
        return r.status, await r.json(), await worse.json()

    status, view, worse = _run(go, folder)
    # a diagram that does not even load: its problem, and its blocks as written
    assert [p["line"] for p in worse["problems"]] == [8] and "oops" in worse["problems"][0]["message"]
    assert [b["name"] for b in worse["blocks"]] == ["ref", "err", "pid", "motor", "rec"]
    assert worse["svg"] is None
    assert status == 200
    assert len(view["problems"]) == 1
    problem = view["problems"][0]
    assert problem["block"] == "pid" and problem["line"] == line and "kq" in problem["message"]
    assert view["svg"] is None  # it does not compile, so it does not draw
    # the inspector still shows the blocks as written
    assert [b["name"] for b in view["blocks"]] == ["ref", "err", "pid", "motor", "rec"]
    pid = next(b for b in view["blocks"] if b["name"] == "pid")
    assert {p["name"]: p["value"] for p in pid["params"]}["kp"] == "Kp"


# ----------------------------------------------------------------------------- runs
def test_run_streams_and_matches_simulate_and_the_cli(folder, tmp_path):
    import simwire
    from simwire.analysis.stepinfo import tracking_metrics
    from simwire.results import Result

    async def go(c):
        r = await c.post("/api/run", json={"path": "motor_pid.yaml", "overrides": {"time.stop": "5"}}, headers=H)
        assert r.status == 200, await r.text()
        started = await r.json()
        events = await _events(c, started["run"])
        state = await (await c.get(f"/api/run/{started['run']}", headers=H)).json()
        replay = await _events(c, started["run"])  # a finished run replays its last data and done
        return started, events, state, replay

    started, events, state, replay = _run(go, folder)
    assert started["queued"] == 0
    names = [n for n, _ in events]
    assert names[-1] == "done" and names.count("done") == 1
    assert "data" in names[:-1] and "progress" in names
    assert [n for n, _ in replay] == ["progress", "data", "done"]
    data = [d for n, d in events if n == "data"][-1]
    done = events[-1][1]
    assert done["status"] == "completed"

    expected = simwire.simulate("motor_pid", overrides={"time.stop": 5})
    t = np.array(data["time"])
    assert 100 < len(t) <= 2000
    idx = np.searchsorted(expected.time, t)
    np.testing.assert_allclose(expected.time[idx], t, rtol=0, atol=1e-12)
    angle = np.array(data["signals"]["rec.angle"][0])
    np.testing.assert_allclose(angle, expected.signal("rec.angle")[idx, 0, 0], rtol=0, atol=1e-12)
    assert t[-1] == pytest.approx(5.0) and angle[-1] == pytest.approx(expected.signal("rec.angle")[-1, 0, 0],
                                                                      abs=1e-12)
    # min/max decimation keeps the peak of the overshoot
    assert angle.max() == pytest.approx(expected.signal("rec.angle").max(), abs=1e-12)
    assert data["units"]["rec.angle"] == "rad"

    cli = Result.read(_cli_run(tmp_path, "time.stop=5"))
    m = tracking_metrics(cli.time, cli.signal("rec.reference")[:, 0, 0], cli.signal("rec.angle")[:, 0, 0])
    got = done["metrics"]["rec.angle"]
    assert 53.0 <= got["overshoot_percent"] <= 54.0
    assert got["overshoot_percent"] == pytest.approx(m.overshoot, abs=1e-9)
    assert got["rise_time"] == pytest.approx(m.rise_time, abs=1e-12)
    assert got["settling_time"] == pytest.approx(m.settling_time, abs=1e-12)
    assert set(done["metrics"]) == {"rec.angle"}  # only the signal with a step reference

    # saved as the CLI saves them
    assert state["status"] == "completed" and state["done"] is True
    out = folder / state["out_dir"]
    assert state["out_dir"].startswith("out/workbench/motor_pid/")
    assert sorted(p.name for p in out.iterdir() if not p.name.startswith(".")) == \
        sorted(p.name for p in (tmp_path / "clitime_stop_5").iterdir() if not p.name.startswith("."))
    saved = Result.read(out)
    np.testing.assert_array_equal(saved.signal("rec.angle"), cli.signal("rec.angle"))
    assert json.loads((out / "meta.json").read_text())["status"] == "completed"


def test_kp_override_changes_the_overshoot_as_the_cli_predicts(folder, tmp_path):
    from simwire.analysis.stepinfo import tracking_metrics
    from simwire.results import Result

    async def go(c):
        r = await c.post("/api/run", json={"path": "motor_pid.yaml",
                                           "overrides": {"time.stop": "5", "pid.kp": "15"}}, headers=H)
        return (await _events(c, (await r.json())["run"]))[-1][1]

    done = _run(go, folder)
    cli = Result.read(_cli_run(tmp_path, "time.stop=5", "pid.kp=15"))
    m = tracking_metrics(cli.time, cli.signal("rec.reference")[:, 0, 0], cli.signal("rec.angle")[:, 0, 0])
    got = done["metrics"]["rec.angle"]["overshoot_percent"]
    assert got == pytest.approx(m.overshoot, abs=1e-9)
    assert got > 60  # the override did change it (53.7 % with kp = 9.5)


def test_stop_keeps_and_saves_the_rows(folder):
    from simwire.results import Result
    name = _python_engine_copy(folder)

    async def go(c):
        r = await c.post("/api/run", json={"path": name, "overrides": {"time.stop": "100"}}, headers=H)
        run_id = (await r.json())["run"]
        stopped = []

        async def on_event(ev, _data):
            if ev == "data" and not stopped:
                r = await c.post(f"/api/run/{run_id}/stop", headers=H)
                stopped.append(await r.json())
        began = time.perf_counter()
        events = await _events(c, run_id, on_event)
        wall = time.perf_counter() - began
        state = await (await c.get(f"/api/run/{run_id}", headers=H)).json()
        return stopped, events, state, wall

    stopped, events, state, wall = _run(go, folder)
    assert stopped == [{"stopping": True, "run": state["run"]}]
    done = events[-1][1]
    assert done["status"] == "interrupted"
    assert state["status"] == "interrupted"
    assert wall < 30  # far less than the ~50 s of the whole run
    t_end = done["meta"]["t_end"]
    assert 0 < t_end < 100
    saved = Result.read(folder / state["out_dir"])
    assert saved.meta["status"] == "interrupted"
    assert len(saved.time) == done["meta"]["steps_done"] + 1
    assert saved.time[-1] == pytest.approx(t_end)
    last = [d for n, d in events if n == "data"][-1]
    assert last["time"][-1] == pytest.approx(t_end)
    assert last["signals"]["rec.angle"][0][-1] == pytest.approx(saved.signal("rec.angle")[-1, 0, 0], abs=1e-12)


def test_two_runs_queue_one_after_the_other(folder):
    name = _python_engine_copy(folder)

    async def go(c):
        first = await (await c.post("/api/run", json={"path": name, "overrides": {"time.stop": "1.5"}},
                                    headers=H)).json()
        second = await (await c.post("/api/run", json={"path": "motor_pid.yaml",
                                                       "overrides": {"time.stop": "0.5"}}, headers=H)).json()
        waiting = await (await c.get(f"/api/run/{second['run']}", headers=H)).json()
        ended = {}

        async def watch(run_id):
            events = await _events(c, run_id)
            ended[run_id] = time.perf_counter()
            return events
        a, b = await asyncio.gather(watch(first["run"]), watch(second["run"]))
        return first, second, waiting, ended, a, b

    first, second, waiting, ended, a, b = _run(go, folder)
    assert first["queued"] == 0 and second["queued"] == 1
    assert waiting["status"] == "queued" and waiting["done"] is False
    assert a[-1][1]["status"] == b[-1][1]["status"] == "completed"
    assert ended[first["run"]] < ended[second["run"]]
    assert b[-1][1]["meta"]["t_end"] == pytest.approx(0.5)


# ----------------------------------------------------------------------------- editing
COMMENTED = """\
# motor_pid with comments, to check that a save keeps them
name: motor_pid
time: {stop: 5, step: 1e-4, solver: rk4}   # the thesis's horizon
parameters:
  Kp: 9.5059   # eq. 3.85
  Ki: 55.3120
  Kd: 0.4084
blocks:
  ref:   {type: source.step, time: 0, initial: 0, final: 1}
  err:   {type: math.sum, signs: "+-"}
  # the controller
  pid:   {type: control.pid, kp: Kp, ki: Ki, kd: Kd, N: 1000}   # filtered derivative
  motor: {type: motor.dc, Jm: 0.1, Bm: 1e-4, Km: 0.633, Kb: 0.633, Ra: 0.3, La: 12e-3}
  rec:   {type: sink.recorder}
connect:
  - ref.out -> [err.in1, rec.reference]
  - err.out -> pid.in
  - pid.out -> [motor.voltage, rec.voltage]
  - motor.angle -> [err.in2, rec.angle]
  - motor.current -> rec.current
"""


def test_save_previews_a_diff_and_keeps_the_rest_of_the_file(folder):
    from simwire.diagram import load_diagram
    path = folder / "commented.yaml"
    path.write_bytes(COMMENTED.encode())

    async def go(c):
        body = {"path": "commented.yaml", "overrides": {"pid.kp": "12"}}
        preview = await c.post("/api/save", json=body, headers=H)
        preview = (preview.status, await preview.json())
        untouched = path.read_bytes()
        saved = await c.post("/api/save", json={**body, "confirm": True}, headers=H)
        return preview, untouched, (saved.status, await saved.json())

    (status, preview), untouched, (saved_status, saved) = _run(go, folder)
    assert status == 200 and preview["saved"] is False
    assert untouched == COMMENTED.encode()
    changed = [ln for ln in preview["diff"].splitlines() if ln[:1] in "+-" and not ln.startswith(("+++", "---"))]
    assert changed == [
        "-  pid:   {type: control.pid, kp: Kp, ki: Ki, kd: Kd, N: 1000}   # filtered derivative",
        "+  pid:   {type: control.pid, kp: 12, ki: Ki, kd: Kd, N: 1000}   # filtered derivative",
    ]
    assert saved_status == 200 and saved["saved"] is True and saved["diff"] == preview["diff"]
    old, new = COMMENTED.encode().split(b"\n"), path.read_bytes().split(b"\n")
    assert len(old) == len(new)
    differ = [i for i, (a, b) in enumerate(zip(old, new)) if a != b]
    assert differ == [11]
    assert new[11] == b"  pid:   {type: control.pid, kp: 12, ki: Ki, kd: Kd, N: 1000}   # filtered derivative"
    assert load_diagram(path).blocks["pid"].values["kp"] == 12
    assert not [p for p in folder.iterdir() if p.name.startswith(".commented")]  # no temporary file left


def test_save_adds_a_missing_parameter_and_time_key(folder):
    from simwire.diagram import load_diagram
    path = folder / "commented.yaml"
    path.write_bytes(COMMENTED.encode())

    async def go(c):
        r = await c.post("/api/apply-gains", json={"path": "commented.yaml", "gains": {"pid.u_max": 24,
                                                                                       "pid.kd": 0.5},
                                                    "confirm": True}, headers=H)
        s = await c.post("/api/save", json={"path": "commented.yaml", "overrides": {"time.stop": "2"},
                                            "confirm": True}, headers=H)
        return r.status, await r.json(), s.status

    status, saved, s_status = _run(go, folder)
    assert status == 200 and s_status == 200 and saved["saved"] is True
    d = load_diagram(path)
    assert d.blocks["pid"].values["u_max"] == 24.0 and d.blocks["pid"].values["kd"] == 0.5
    assert float(d.time.stop) == 2.0
    text = path.read_text()
    for comment in ("# motor_pid with comments", "# the thesis's horizon", "# eq. 3.85", "# the controller",
                    "# filtered derivative"):
        assert comment in text
    assert sum(a != b for a, b in zip(COMMENTED.splitlines(), text.splitlines())) == 2


def test_invalid_overrides_are_400_naming_block_and_param(folder):
    async def go(c):
        out = {}
        for label, url, body in [
            ("run unknown param", "/api/run", {"path": "motor_pid.yaml", "overrides": {"pid.kq": "3"}}),
            ("run bad value", "/api/run", {"path": "motor_pid.yaml", "overrides": {"pid.kp": "abc"}}),
            ("run unknown block", "/api/run", {"path": "motor_pid.yaml", "overrides": {"pidx.kp": "3"}}),
            ("save bad value", "/api/save", {"path": "motor_pid.yaml", "overrides": {"pid.kp": "abc"},
                                             "confirm": True}),
            ("save unknown param", "/api/save", {"path": "motor_pid.yaml", "overrides": {"pid.kq": "1"},
                                                 "confirm": True}),
        ]:
            r = await c.post(url, json=body, headers=H)
            out[label] = (r.status, await r.json())
        return out

    out = _run(go, folder)
    for label, (status, body) in out.items():
        assert status == 400, label
        assert "pid" in body["error"], label
    assert "kq" in out["run unknown param"][1]["error"] and "kq" in out["save unknown param"][1]["error"]
    assert "kp" in out["run bad value"][1]["error"] and "'abc'" in out["save bad value"][1]["error"]
    assert "no block 'pidx'" in out["run unknown block"][1]["error"]
    assert out["run unknown param"][1]["problems"][0]["block"] == "pid"
    assert str(folder) not in out["run bad value"][1]["error"]  # the page's names, not the disk's
    assert (folder / "motor_pid.yaml").read_bytes() == MOTOR_PID.read_bytes()


# ----------------------------------------------------------------------------- analysis
def test_analysis_routes_answer_501_without_the_analysis_module(folder, monkeypatch):
    monkeypatch.setattr(wb, "_analysis", lambda: None)

    async def go(c):
        out = {}
        for url in ["/api/linearize", "/api/rlocus", "/api/rlocus/point", "/api/design", "/api/export-fmu",
                    "/api/report"]:
            r = await c.post(url, json={"path": "motor_pid.yaml", "session": "x", "plant": "1/s^2"}, headers=H)
            out[url] = (r.status, (await r.json())["error"])
        return out

    for url, (status, error) in _run(go, folder).items():
        assert status == 501, url
        assert "not available" in error


# ----------------------------------------------------------------------------- command line
def test_command_line_prints_the_url_and_stops_on_sigterm(folder):
    import signal
    import urllib.error
    import urllib.request
    proc = subprocess.Popen([sys.executable, "-m", "simwire.workbench", str(folder), "--no-browser"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline().strip()
        assert line.startswith("simwire workbench: http://127.0.0.1:") and "/?token=" in line
        url = line.split(": ", 1)[1]
        token = url.split("token=", 1)[1]
        assert len(token) >= 32
        base = url.split("/?", 1)[0]
        with pytest.raises(urllib.error.HTTPError) as refused:
            urllib.request.urlopen(base + "/api/diagrams", timeout=10)
        assert refused.value.code == 403
        with urllib.request.urlopen(f"{base}/api/diagrams?token={token}", timeout=10) as r:
            assert [d["path"] for d in json.load(r)["diagrams"] if d["source"] == "folder"] == ["motor_pid.yaml"]
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(15) == 0
        assert "stopped" in proc.stdout.read()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_add_commands_parses_the_options():
    import argparse
    from simwire.cli_workbench import add_commands, cmd_workbench
    parser = argparse.ArgumentParser()
    add_commands(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["workbench"])
    assert (args.folder, args.host, args.port, args.no_browser, args.token) == (".", "127.0.0.1", 0, False, None)
    args = parser.parse_args(["workbench", "diagrams", "--port", "8765", "--no-browser", "--token", "t" * 10])
    assert (args.folder, args.port, args.no_browser, args.token, args.func) == \
        ("diagrams", 8765, True, "t" * 10, cmd_workbench)
    with pytest.raises(SystemExit):
        parser.parse_args(["workbench", "--port", "70000"])


def test_linearize_and_root_locus_routes_give_the_motor_physics(folder):
    if wb._analysis() is None:
        pytest.skip("runner/workbench/analysis.py is not there yet (the routes answer 501)")
    # motor.dc from voltage to angle: Km / (s ((Jm s + Bm)(La s + Ra) + Km Kb)), the block's equations
    Jm, Bm, Km, Kb, Ra, La = 0.1, 1e-4, 0.633, 0.633, 0.3, 12e-3
    den = np.array([Jm * La, Jm * Ra + Bm * La, Bm * Ra + Km * Kb, 0.0]) / (Jm * La)
    num = np.array([Km]) / (Jm * La)

    async def go(c):
        lin = await c.post("/api/linearize", json={"path": "motor_pid.yaml", "input": "motor.voltage",
                                                   "output": "motor.angle"}, headers=H)
        loc = await c.post("/api/rlocus", json={"path": "motor_pid.yaml", "input": "motor.voltage",
                                                "output": "motor.angle"}, headers=H)
        loc_data = await loc.json()
        point = await c.post("/api/rlocus/point", json={"session": loc_data["session"], "gain": 2.0}, headers=H)
        bad_port = await c.post("/api/linearize", json={"path": "motor_pid.yaml", "input": "motor.nope",
                                                        "output": "motor.angle"}, headers=H)
        outside = await c.post("/api/linearize", json={"path": "../x.yaml", "input": "motor.voltage",
                                                       "output": "motor.angle"}, headers=H)
        return (lin.status, await lin.json()), (loc.status, loc_data), (point.status, await point.json()), \
            (bad_port.status, await bad_port.json()), outside.status

    (ls, lin), (rs, loc), (ps, point), (bs, bad), outside = _run(go, folder)
    assert ls == rs == ps == 200
    np.testing.assert_allclose(lin["den"], den, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(lin["num"], num, rtol=1e-6)
    closed = np.roots(np.polyadd(den, 2.0 * num))
    got = [complex(re, im) for re, im in point["poles"]]
    np.testing.assert_allclose(sorted(closed, key=lambda z: (z.real, z.imag)),
                               sorted(got, key=lambda z: (z.real, z.imag)), rtol=1e-6, atol=1e-9)
    assert point["gain"] == 2.0
    assert bs == 400 and "nope" in bad["error"]
    assert outside == 404


def test_tune_streams_convergence_and_writes_tune_json(folder):
    spec = REPO / "benchmarks" / "tune_specs" / "motor_pid.yaml"
    if not spec.is_file():
        pytest.skip("benchmarks/tune_specs/motor_pid.yaml is not in this checkout")
    shutil.copy(spec, folder / "tune.yaml")
    text = (folder / "motor_pid.yaml").read_text().replace("time: {stop: 5,", "time: {stop: 1,")
    (folder / "motor_pid.yaml").write_text(text)

    async def go(c):
        r = await c.post("/api/tune", json={"path": "motor_pid.yaml", "spec": "tune.yaml", "iterations": 4,
                                            "particles": 6, "seed": 3}, headers=H)
        assert r.status == 200, await r.text()
        run_id = (await r.json())["run"]
        events = await _events(c, run_id)
        state = await (await c.get(f"/api/run/{run_id}", headers=H)).json()
        outside = await c.post("/api/tune", json={"path": "motor_pid.yaml", "spec": "../tune.yaml"}, headers=H)
        return events, state, outside.status

    events, state, outside = _run(go, folder)
    conv = [d for n, d in events if n == "convergence"]
    assert [d["iteration"] for d in conv] == [1, 2, 3, 4]
    best = [d["best"] for d in conv]
    assert all(b2 <= b1 for b1, b2 in zip(best, best[1:]))  # the best cost never gets worse
    assert all(d["mean"] >= d["best"] for d in conv)
    done = events[-1][1]
    assert events[-1][0] == "done" and done["status"] == "completed"
    written = json.loads((folder / state["out_dir"] / "tune.json").read_text())
    assert written["history"]["best_cost"] == pytest.approx(best)
    assert done["meta"]["best"] == pytest.approx(written["best"])
    assert outside == 404


def test_file_overrides_may_not_leave_the_folder(folder, tmp_path):
    (tmp_path / "secret.csv").write_text("time,y\n0,1\n1,2\n")
    (folder / "table.csv").write_text("time,y\n0,1\n1,2\n")
    (folder / "lookup.yaml").write_text("""\
name: lookup
time: {stop: 1, step: 0.1}
blocks:
  src: {type: source.table, file: table.csv, columns: [y]}
  rec: {type: sink.recorder}
connect:
  - src.y -> rec.y
""")

    async def go(c):
        out = {}
        for label, value in [("outside", "../secret.csv"), ("absolute", str(tmp_path / "secret.csv")),
                             ("inside", "table.csv")]:
            r = await c.post("/api/run", json={"path": "lookup.yaml", "overrides": {"src.file": value}}, headers=H)
            out[label] = (r.status, await r.json())
        r = await c.post("/api/save", json={"path": "lookup.yaml", "overrides": {"src.file": "../secret.csv"}},
                         headers=H)
        out["save"] = (r.status, await r.json())
        return out

    out = _run(go, folder)
    for label in ("outside", "absolute", "save"):
        status, body = out[label]
        assert status == 400, label
        assert "outside the workbench folder" in body["error"] and "src.file" in body["error"], label
    assert out["inside"][0] == 200, out["inside"]


def test_a_sweep_streams_every_member_with_its_metrics(folder):
    import simwire
    from simwire.analysis.stepinfo import tracking_metrics

    async def go(c):
        r = await c.post("/api/run", json={"path": "motor_pid.yaml", "overrides": {"time.stop": "5"},
                                           "sweep": ["pid.kp=[5, 7]"]}, headers=H)
        assert r.status == 200, await r.text()
        return await _events(c, (await r.json())["run"])

    events = _run(go, folder)
    data, done = [d for n, d in events if n == "data"][-1], events[-1][1]
    expected = simwire.simulate("motor_pid", overrides={"time.stop": 5}, sweep=["pid.kp=[5, 7]"])
    assert data["batch"] == 2 and data["members"] == [0, 1]
    idx = np.searchsorted(expected.time, data["time"])
    for k in (0, 1):
        np.testing.assert_allclose(data["signals"]["rec.angle"][k], expected.signal("rec.angle")[idx, k, 0],
                                   rtol=0, atol=1e-12)
    want = [tracking_metrics(expected.time, expected.signal("rec.reference")[:, k, 0],
                             expected.signal("rec.angle")[:, k, 0]).overshoot for k in (0, 1)]
    got = [m["overshoot_percent"] for m in done["metrics"]["rec.angle"]["members"]]
    assert got == pytest.approx(want, abs=1e-9)
    assert want[0] != pytest.approx(want[1], abs=1.0)  # the members differ


def test_a_queued_run_stopped_never_starts_and_unknown_runs_are_404(folder):
    name = _python_engine_copy(folder)

    async def go(c):
        first = await (await c.post("/api/run", json={"path": name, "overrides": {"time.stop": "50"}},
                                    headers=H)).json()
        second = await (await c.post("/api/run", json={"path": "motor_pid.yaml"}, headers=H)).json()
        await c.post(f"/api/run/{second['run']}/stop", headers=H)
        await c.post(f"/api/run/{first['run']}/stop", headers=H)
        a = await _events(c, first["run"])
        b = await _events(c, second["run"])
        state = await (await c.get(f"/api/run/{second['run']}", headers=H)).json()
        unknown = [(await c.get("/api/run/nope", headers=H)).status,
                   (await c.get("/api/run/nope/events", headers=H)).status,
                   (await c.post("/api/run/nope/stop", headers=H)).status]
        return a[-1][1], b, state, unknown

    a_done, b, state, unknown = _run(go, folder)
    assert a_done["status"] == "interrupted" and a_done["meta"]["t_end"] < 50
    assert [n for n, _ in b] == ["done"]
    assert b[0][1]["status"] == "interrupted" and b[0][1]["reason"] == "stopped before it started"
    assert state["out_dir"] is None and not (folder / "out" / "workbench" / "motor_pid" / state["run"]).exists()
    assert (folder / "out" / "workbench" / "motor_pid").is_dir()  # the first one's folder
    assert unknown == [404, 404, 404]


SWEEP30 = ["pid.kp=[" + ", ".join(f"{2 + 0.5 * k:g}" for k in range(30)) + "]"]


def test_a_sweep_envelope_spans_all_members(folder):
    import simwire

    async def go(c):
        r = await c.post("/api/run", json={"path": "motor_pid.yaml", "overrides": {"time.stop": "1"},
                                           "sweep": SWEEP30}, headers=H)
        assert r.status == 200, await r.text()
        return await _events(c, (await r.json())["run"])

    events = _run(go, folder)
    datas = [d for n, d in events if n == "data"]
    data = datas[-1]
    assert all(d["span"] == [0.0, 1.0] for d in datas)
    assert data["batch"] == 30 and len(data["members"]) == 30
    expected = simwire.simulate("motor_pid", overrides={"time.stop": 1}, sweep=SWEEP30)
    idx = np.searchsorted(expected.time, data["time"])
    np.testing.assert_array_equal(expected.time[idx], data["time"])
    assert set(data["envelope"]) == set(data["signals"])
    for key in ("rec.angle", "rec.voltage"):
        rows = expected.signal(key)[idx, :, 0]
        assert rows.shape[1] == 30
        env = data["envelope"][key]
        want = {"min": rows.min(axis=1), "max": rows.max(axis=1)}
        for q in (5, 50, 95):
            want[f"p{q}"] = np.percentile(rows, q, axis=1)
        assert set(env) == set(want)
        for name, values in want.items():
            np.testing.assert_allclose(np.array(env[name], dtype=float), values, rtol=0, atol=1e-12, err_msg=name)
        assert np.ptp(want["p50"]) > 0 and (np.array(env["max"]) - np.array(env["min"])).max() > 1e-3


def test_envelope_leaves_out_failed_members():
    from simwire.workbench.runs import envelope
    rows = np.array([[1.0, 2.0, 3.0], [1.0, np.nan, 3.0], [np.nan, np.nan, np.nan]])
    env = envelope(rows)
    assert env["min"][:2].tolist() == [1.0, 1.0] and env["max"][:2].tolist() == [3.0, 3.0]
    assert env["p50"][:2].tolist() == [2.0, 2.0]
    assert all(np.isnan(env[k][2]) for k in env)


def test_a_sub_diagram_block_names_its_file_and_the_file_opens_and_runs(folder):
    lib = folder / "lib"
    lib.mkdir()
    (lib / "gain.yaml").write_text("blocks:\n  k: {type: math.gain, k: 3.0}  # the inner gain\n"
                                   "inputs:\n  u: k.in\noutputs:\n  y: k.out\n")
    (folder / "outer.yaml").write_text("name: outer\ntime: {stop: 0.2, step: 0.1}\nblocks:\n"
                                       "  c: {type: source.constant, value: 2.0}\n"
                                       "  g: {type: diagram, file: lib/gain.yaml}\n"
                                       "  rec: {type: sink.recorder}\n"
                                       "connect:\n  - c.out -> g.u\n  - g.y -> rec.y\n")

    async def go(c):
        outer = await (await c.get("/api/diagram", params={"path": "outer.yaml"}, headers=H)).json()
        inner = await c.get("/api/diagram", params={"path": "lib/gain.yaml"}, headers=H)
        start = await (await c.post("/api/run", json={"path": "outer.yaml", "overrides": {"g/k.k": "4"}},
                                    headers=H)).json()
        events = await _events(c, start["run"])
        return outer, inner.status, events

    outer, inner_status, events = _run(go, folder)
    blocks = {b["name"]: b for b in outer["blocks"]}
    assert blocks["g/k"]["subdiagram"] == "lib/gain.yaml" and blocks["c"]["subdiagram"] is None
    assert {p["name"]: p["value"] for p in blocks["g/k"]["params"]}["k"] == "3.0"
    assert inner_status == 200
    data = [d for name, d in events if name == "data"][-1]
    # the override reached the inner block: 2 * 4, against 2 * 3 as written
    assert np.asarray(data["signals"]["rec.y"], float).ravel()[-1] == 8.0
