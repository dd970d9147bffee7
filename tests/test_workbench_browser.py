"""The workbench page in a real browser: headless Debian chromium driven by Selenium against the
real server (simwire.workbench.server.serve) over a temporary folder holding motor_pid.yaml.

Every number the page shows is checked against one computed here independently: the run's
overshoot against simwire.simulate + simwire.analysis.stepinfo.tracking_metrics, the root
locus's gain and poles against the API's own answer and python-control's closed loop.
Screenshots of each view go to out/workbench/screenshots/.

Needs ``apt-get install chromium chromium-driver`` and ``pip install selenium`` (skipped,
naming them, otherwise).
"""

from __future__ import annotations

import json
import shutil
import urllib.error
import urllib.request

import numpy as np
import pytest

from conftest import DIAGRAMS, REPO, line_of
import workbench_browser as wb

pytestmark = pytest.mark.slow

_why = wb.missing()
if _why:
    pytest.skip(_why, allow_module_level=True)

from selenium.webdriver.common.action_chains import ActionChains  # noqa: E402
from selenium.webdriver.common.by import By  # noqa: E402
from selenium.webdriver.common.keys import Keys  # noqa: E402

SHOTS = REPO / "out" / "workbench" / "screenshots"
KNEE = {"plant": "3.492/s^2", "controller": "(z-0.6475)/z", "dt": "1/69.9", "hold": "foh"}


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    path = tmp_path_factory.mktemp("workbench")
    shutil.copy(DIAGRAMS / "motor_pid.yaml", path / "motor_pid.yaml")
    # a copy with an unknown parameter on pid: the problems view
    text = (DIAGRAMS / "motor_pid.yaml").read_text()
    assert "{type: control.pid, kp:" in text
    (path / "broken.yaml").write_text(text.replace("{type: control.pid, kp:", "{type: control.pid, kq: 3, kp:"))
    # a short PSO (8 particles x 15 iterations) for the Tune action
    spec = (REPO / "benchmarks" / "tune_specs" / "motor_pid.yaml").read_text()
    assert "options: {seed: 1}" in spec
    (path / "tune.yaml").write_text(spec.replace("options: {seed: 1}", "options: {seed: 1, particles: 8, iterations: 15}"))
    return path


@pytest.fixture(scope="module")
def server(folder):
    return wb.Server(folder)


@pytest.fixture(scope="module")
def driver(server):
    d = wb.make_driver()
    try:
        wb.open_page(d, server)
        yield d
    finally:
        d.quit()


def shot(driver, name):
    """A screenshot of the whole page (the window grown to the page's height, then back)."""
    SHOTS.mkdir(parents=True, exist_ok=True)
    size = driver.get_window_size()
    inner = driver.execute_script("return window.innerHeight")
    height = driver.execute_script("return document.documentElement.scrollHeight")
    if height > inner:
        driver.set_window_size(size["width"], size["height"] + height - inner)
    driver.save_screenshot(str(SHOTS / f"{name}.png"))
    driver.set_window_size(size["width"], size["height"])


def tab(driver, name):
    driver.find_element(By.CSS_SELECTOR, f"#tabs button[data-tab={name}]").click()


def overshoot_on_page(driver, signal="rec.angle"):
    e = driver.find_element(By.ID, f"metric-{signal}-overshoot")
    return float(e.get_attribute("data-value")), e.text


def expected_overshoot(folder, overrides):
    """The CLI-equivalent run's overshoot of rec.angle (simwire.simulate + tracking_metrics)."""
    import simwire
    from simwire.analysis.stepinfo import tracking_metrics
    r = simwire.simulate(folder / "motor_pid.yaml", overrides=overrides)
    m = tracking_metrics(r.time, r["rec.reference"], r["rec.angle"])
    return m.overshoot


def click_block(driver, name):
    block = driver.find_element(By.CSS_SELECTOR, f"#diagram-svg [data-block='{name}'], #diagram-svg [id='block-{name}']")
    ActionChains(driver).move_to_element(block).click().perform()
    wb.wait_for(driver, lambda d: d.execute_script("return document.body.dataset.inspected") == name,
                what=f"the inspector of {name}")


def type_override(driver, field_id, value, key):
    """Type ``value`` into the field ``field_id`` and wait for override ``key`` in the list."""
    field = driver.find_element(By.ID, field_id)
    field.clear()
    field.send_keys(value, Keys.ENTER)
    wb.wait_for(driver, lambda d: d.execute_script(
        f"return document.querySelector('#override-list li[data-key=\"{key}\"]') !== null"),
        what=f"the {key} override")


# ----------------------------------------------------------------------------- runs
def test_run_default_overshoot_matches_simwire(driver, folder):
    tab(driver, "diagram")
    shot(driver, "diagram")
    click_block(driver, "pid")
    type_override(driver, "time-stop", "5.0", "time.stop")  # time.stop 5, typed in the time box
    shot(driver, "inspector")
    status, _ = wb.run_and_wait(driver)
    assert status == "completed"
    value, text = overshoot_on_page(driver)
    assert 53.0 <= value <= 54.0, text
    assert text.endswith("%")
    assert abs(value - expected_overshoot(folder, {"time.stop": 5})) < 0.1
    n_scopes = len(driver.find_elements(By.CSS_SELECTOR, "#scopes .scope canvas"))
    assert n_scopes >= 4  # rec.reference, rec.voltage, rec.angle, rec.current
    # the cursor puts values in the legend; a drag zooms, a double-click resets
    over = driver.find_element(By.CSS_SELECTOR, ".scope[data-signal='rec.angle'] .u-over")
    x_range = "const x = window.simwireWorkbench.state.scopes.get('rec.angle').plot.scales.x; return [x.min, x.max]"
    full = driver.execute_script(x_range)
    assert full == [0, 5]  # the run's span, from its first data on
    width = over.size["width"]
    ActionChains(driver).move_to_element_with_offset(over, -width // 4, 0).perform()
    legend = driver.find_element(By.CSS_SELECTOR, ".scope[data-signal='rec.angle'] .u-legend").text
    assert any(ch.isdigit() for ch in legend.split("this run")[-1]), legend
    ActionChains(driver).move_to_element_with_offset(over, -width // 3, 0).click_and_hold() \
        .move_by_offset(width // 4, 0).release().perform()
    zoomed = driver.execute_script(x_range)
    assert zoomed[1] - zoomed[0] < 0.5 * (full[1] - full[0]), (full, zoomed)
    shot(driver, "run_zoomed")
    ActionChains(driver).double_click(over).perform()
    assert driver.execute_script(x_range) == full
    shot(driver, "run")


def test_inspector_override_changes_the_run(driver, folder):
    first, _ = overshoot_on_page(driver)
    tab(driver, "diagram")
    click_block(driver, "pid")
    type_override(driver, "param-pid.kp", "5", "pid.kp")
    status, _ = wb.run_and_wait(driver)
    assert status == "completed"
    value, text = overshoot_on_page(driver)
    expected = expected_overshoot(folder, {"pid.kp": 5, "time.stop": 5})
    assert abs(value - expected) < 0.1, (text, expected)
    # kp 9.5 -> 5 moves the overshoot by 0.4 %: the page shows the new run, not the old one
    assert abs(expected - first) > 0.3 and abs(value - first) > 0.3, (first, value, expected)
    # the earlier run is overlaid: its series sits in the legend of the angle scope
    legend = driver.find_element(By.CSS_SELECTOR, ".scope[data-signal='rec.angle'] .u-legend").text
    assert "run" in legend and legend.count("run") >= 2, legend
    shot(driver, "run_overlay")


def test_a_sweep_shows_its_envelope(driver, folder):
    import simwire
    tab(driver, "diagram")
    driver.find_element(By.CSS_SELECTOR, "#override-list li[data-key='pid.kp'] button").click()
    stop = driver.find_element(By.ID, "time-stop")
    stop.clear()
    stop.send_keys("1", Keys.ENTER)
    sweep = ["pid.kp=[" + ", ".join(f"{2 + 0.5 * k:g}" for k in range(30)) + "]"]
    tab(driver, "run")
    box = driver.find_element(By.ID, "sweep")
    box.clear()
    box.send_keys(sweep[0])
    overlay = driver.find_element(By.ID, "overlay")
    if overlay.is_selected():
        overlay.click()  # this run alone: one time axis
    try:
        status, _ = wb.run_and_wait(driver)
        assert status == "completed"
        info = driver.execute_script("""
            const s = window.simwireWorkbench.state.scopes.get('rec.angle');
            return {labels: s.plot.series.map((x) => x.label), bands: s.plot.bands.map((b) => b.series),
                    min: s.plot.scales.x.min, max: s.plot.scales.x.max, envelope: s.box.dataset.envelope,
                    median: s.plot.data[s.plot.series.findIndex((x) => x.label === 'median')],
                    time: s.plot.data[0],
                    legend: [...s.box.querySelectorAll('.u-legend .u-series')].filter((r) => r.style.display !== 'none')
                              .map((r) => r.textContent)}""")
        assert info["envelope"] == "1"
        labels = info["labels"]
        for name in ("max", "min", "p95", "p5", "median", "30 members"):
            assert name in labels, labels
        assert sorted(map(tuple, info["bands"])) == sorted([(labels.index("max"), labels.index("min")),
                                                            (labels.index("p95"), labels.index("p5"))])
        assert [info["min"], info["max"]] == [0, 1]
        assert any("30 members" in t for t in info["legend"]) and not any("member 1" in t for t in info["legend"])
        expected = simwire.simulate(folder / "motor_pid.yaml", overrides={"time.stop": 1}, sweep=sweep)
        idx = np.searchsorted(expected.time, info["time"])
        np.testing.assert_allclose(info["median"], np.median(expected.signal("rec.angle")[idx, :, 0], axis=1),
                                   rtol=0, atol=1e-12)
        shot(driver, "run_envelope")
    finally:
        if not driver.find_element(By.ID, "overlay").is_selected():
            driver.find_element(By.ID, "overlay").click()
        box = driver.find_element(By.ID, "sweep")
        box.clear()
        tab(driver, "diagram")
        stop = driver.find_element(By.ID, "time-stop")
        stop.clear()
        stop.send_keys("5.0", Keys.ENTER)
        click_block(driver, "pid")  # the kp override back, as test_save_overrides_to_file expects
        type_override(driver, "param-pid.kp", "5", "pid.kp")


def test_choice_parameters_have_a_drop_down(driver):
    tab(driver, "diagram")
    click_block(driver, "pid")
    select = driver.find_element(By.ID, "param-pid.anti_windup")
    assert select.tag_name == "select"
    options = [o.get_attribute("value") for o in select.find_elements(By.TAG_NAME, "option")]
    assert options == ["clamping", "back_calculation", "none"], options
    assert select.get_attribute("value") == "clamping"
    has = "return document.querySelector('#override-list li[data-key=\"pid.anti_windup\"]') !== null"
    from selenium.webdriver.support.ui import Select
    Select(select).select_by_value("none")
    wb.wait_for(driver, lambda d: d.execute_script(has), what="the anti_windup override")
    assert "changed" in driver.find_element(By.ID, "param-pid.anti_windup").get_attribute("class")
    shot(driver, "inspector_choice")
    Select(driver.find_element(By.ID, "param-pid.anti_windup")).select_by_value("clamping")
    wb.wait_for(driver, lambda d: not d.execute_script(has), what="the override gone (the default again)")


# ----------------------------------------------------------------------------- root locus
def _match(a, b):
    """Greatest distance between two pole sets paired nearest first."""
    a, b = list(a), list(b)
    assert len(a) == len(b), (a, b)
    worst = 0.0
    for p in a:
        j = int(np.argmin([abs(p - q) for q in b]))
        worst = max(worst, abs(p - b.pop(j)))
    return worst


def test_root_locus_drag(driver, server):
    import control as ct
    tab(driver, "analysis")
    for field, value in (("rl-plant", KNEE["plant"]), ("rl-controller", KNEE["controller"]), ("rl-dt", KNEE["dt"])):
        e = driver.find_element(By.ID, field)
        e.clear()
        e.send_keys(value)
    driver.execute_script("document.getElementById('rl-hold').value = arguments[0]", KNEE["hold"])
    driver.find_element(By.ID, "rl-draw").click()
    canvas = driver.find_element(By.ID, "rlocus-canvas")
    session = wb.wait_for(driver, lambda d: canvas.get_attribute("data-session"), what="the locus drawn")
    # where to drag: a point of the locus (the test's own /api/rlocus answer), near the unit circle's inside
    locus = server.api("/api/rlocus", dict(KNEE))
    gains = np.asarray(locus["gains"])
    branches = [np.asarray([complex(*p) for p in b]) for b in locus["branches"]]
    near = 0.6918 + 0.3624j  # the knee design's closed-loop pole (simwire design pd, 20 %, 0.041 s)
    target = min((p for b in branches for p in b), key=lambda p: abs(p - near))
    assert abs(target - near) < 0.05
    start = driver.execute_script("return window.simwireWorkbench.locusClientPoint(arguments[0], arguments[1])",
                                  0.95, 0.05)
    end = driver.execute_script("return window.simwireWorkbench.locusClientPoint(arguments[0], arguments[1])",
                                target.real, target.imag)
    rect = driver.execute_script("const r = arguments[0].getBoundingClientRect(); return [r.left, r.top, r.width, r.height]",
                                 canvas)
    cx, cy = rect[0] + rect[2] / 2, rect[1] + rect[3] / 2
    chain = ActionChains(driver).move_to_element_with_offset(canvas, int(start[0] - cx), int(start[1] - cy)).click_and_hold()
    for f in (0.25, 0.5, 0.75, 1.0):  # a drag of several moves, the last on the target
        chain.move_to_element_with_offset(canvas, int(start[0] + f * (end[0] - start[0]) - cx),
                                          int(start[1] + f * (end[1] - start[1]) - cy))
    chain.release().perform()
    wb.wait_for(driver, lambda d: d.execute_script("return document.body.dataset.rlocusBusy") == "0"
                and d.find_element(By.ID, "rlocus-gain").get_attribute("data-request"), what="the dragged point's answer")
    sent = json.loads(driver.find_element(By.ID, "rlocus-gain").get_attribute("data-request"))["point"]
    assert abs(complex(*sent) - target) < 0.02, (sent, target)  # the last move is what is shown
    gain = float(driver.find_element(By.ID, "rlocus-gain").get_attribute("data-value"))
    poles = [complex(*p) for p in json.loads(driver.find_element(By.ID, "rlocus-poles").get_attribute("data-value"))]
    # the API's answer for the same point
    answer = server.api("/api/rlocus/point", {"session": session, "point": sent})
    assert abs(gain - answer["gain"]) <= 1e-9 * max(1.0, abs(answer["gain"]))
    assert _match(poles, [complex(*p) for p in answer["poles"]]) < 1e-6
    # python-control's closed loop of 1 + k C P at that gain
    T = 1 / 69.9
    P = ct.sample_system(ct.tf([3.492], [1, 0, 0]), T, method="foh")
    C = ct.tf([1, -0.6475], [1, 0], T)
    expected = ct.poles(ct.feedback(gain * C * P, 1))
    assert _match(poles, expected) < 1e-6, (poles, expected)
    assert gain > 0 and driver.find_element(By.ID, "rlocus-overshoot").text != "–"
    driver.find_element(By.ID, "linearize").click()  # the diagram's Bode plots in the same screenshot
    wb.wait_for(driver, lambda d: d.find_elements(By.CSS_SELECTOR, "#bode-phase canvas"), what="the Bode plots")
    shot(driver, "analysis")


def test_design_and_apply_gains_preview(driver, folder):
    from simwire.analysis import design
    tab(driver, "analysis")
    driver.find_element(By.ID, "ds-run").click()
    wb.wait_for(driver, lambda d: d.find_elements(By.CSS_SELECTOR, "#ds-table tr"), what="the design table")
    rows = {r.find_elements(By.TAG_NAME, "td")[0].text: r.find_elements(By.TAG_NAME, "td")[1].text
            for r in driver.find_elements(By.CSS_SELECTOR, "#ds-table tr")}
    expected = design(KNEE["plant"], "pd", overshoot=20, rise_time=0.041, dt=KNEE["dt"], hold=KNEE["hold"])
    kp = float(next(v for k, v in rows.items() if "(kp)" in k).split()[0])
    assert abs(kp - expected.gains["kp"]) <= 1e-3 * abs(expected.gains["kp"]), (rows, expected.gains)
    before = (folder / "motor_pid.yaml").read_text()
    driver.find_element(By.ID, "ds-apply").click()
    dialog = driver.find_element(By.ID, "diff-dialog")
    wb.wait_for(driver, lambda d: dialog.is_displayed() and "kp" in d.find_element(By.ID, "diff-text").text,
                what="the apply-gains diff")
    added = [line for line in driver.find_element(By.ID, "diff-text").text.splitlines() if line.startswith("+ ")
             or (line.startswith("+") and not line.startswith("+++"))]
    assert any("kp" in line and f"{expected.gains['kp']:.4g}"[:4] in line for line in added), added
    shot(driver, "apply_gains")
    driver.find_element(By.ID, "diff-cancel").click()
    assert (folder / "motor_pid.yaml").read_text() == before  # a preview writes nothing


def test_save_overrides_to_file(driver, folder):
    tab(driver, "diagram")
    keys = [li.get_attribute("data-key") for li in driver.find_elements(By.CSS_SELECTOR, "#override-list li[data-key]")]
    assert "pid.kp" in keys, keys  # from test_inspector_override_changes_the_run
    for key in keys:  # keep only pid.kp
        if key != "pid.kp":
            driver.find_element(By.CSS_SELECTOR, f"#override-list li[data-key='{key}'] button").click()
    driver.find_element(By.ID, "save-file").click()
    wb.wait_for(driver, lambda d: d.find_element(By.ID, "diff-dialog").is_displayed()
                and "kp" in d.find_element(By.ID, "diff-text").text, what="the save diff")
    driver.find_element(By.ID, "diff-confirm").click()
    wb.wait_for(driver, lambda d: not d.find_elements(By.CSS_SELECTOR, "#override-list li[data-key]"),
                what="the overrides cleared after saving")
    import yaml
    saved = yaml.safe_load((folder / "motor_pid.yaml").read_text())
    original = yaml.safe_load((DIAGRAMS / "motor_pid.yaml").read_text())
    assert saved["blocks"]["pid"]["kp"] == 5
    original["blocks"]["pid"]["kp"] = 5
    assert saved == original  # nothing else changed


def test_actions_export_fmu_and_report(driver, folder):
    tab(driver, "actions")
    options = [o.get_attribute("value") for o in driver.find_elements(By.CSS_SELECTOR, "#fmu-block option")]
    assert {"", "pid", "motor"} <= set(options)
    driver.execute_script("document.getElementById('fmu-block').value = 'motor'")
    driver.find_element(By.ID, "fmu-export").click()
    link = wb.wait_for(driver, lambda d: d.find_elements(By.CSS_SELECTOR, "#fmu-result a[data-file]"), timeout=60,
                       what="the exported FMU")[0]
    fmu = folder / link.get_attribute("data-file")
    assert fmu.suffix == ".fmu" and fmu.is_file()
    import zipfile
    assert "modelDescription.xml" in zipfile.ZipFile(fmu).namelist()
    driver.find_element(By.ID, "report-write").click()
    link = wb.wait_for(driver, lambda d: d.find_elements(By.CSS_SELECTOR, "#report-result a[data-file]"), timeout=60,
                       what="the written report")[0]
    report = folder / link.get_attribute("data-file")
    assert report.is_file() and "motor_pid" in report.read_text()
    driver.find_element(By.ID, "tune-spec").send_keys("tune.yaml")
    driver.find_element(By.ID, "tune-start").click()
    wb.wait_for(driver, lambda d: d.find_element(By.ID, "tune-status").text.startswith("completed"), timeout=60,
                what="the tuning done")
    iterations = driver.execute_script("return window.simwireWorkbench.state.plots.tune.data[0].length")
    assert iterations == 15
    shot(driver, "actions")


def test_problems_marked_on_their_blocks(driver, folder):
    tab(driver, "diagram")
    driver.find_element(By.CSS_SELECTOR, "#diagram-list li[data-path='broken.yaml']").click()
    wb.wait_for(driver, lambda d: d.execute_script("return document.body.dataset.diagram") == "broken.yaml",
                what="broken.yaml open")
    pid = driver.find_element(By.CSS_SELECTOR, "#diagram-svg [data-block='pid']")
    assert "wb-problem" in pid.get_attribute("class")
    assert "kq" in pid.get_attribute("data-problem")
    items = [li.text for li in driver.find_elements(By.CSS_SELECTOR, "#problems li")]
    line = line_of(folder / "broken.yaml", "kq: 3")
    assert any(t.startswith(f"line {line}") and "kq" in t for t in items), items
    ActionChains(driver).move_to_element(pid).perform()  # the tooltip in the screenshot
    shot(driver, "problems")
    driver.find_element(By.CSS_SELECTOR, "#diagram-list li[data-path='motor_pid.yaml']").click()
    wb.wait_for(driver, lambda d: d.execute_script("return document.body.dataset.diagram") == "motor_pid.yaml",
                what="motor_pid.yaml open again")


# ----------------------------------------------------------------------------- security
def _status(url, headers=None):
    try:
        with urllib.request.urlopen(urllib.request.Request(url, headers=headers or {}), timeout=20) as resp:
            return resp.status
    except urllib.error.HTTPError as exc:
        return exc.code


def test_token_and_folder_are_enforced(server):
    assert _status(server.base + "/api/diagrams") == 403
    assert _status(server.base + "/api/diagrams?token=wrong-token-123") == 403
    assert _status(server.base + "/static/app.js") == 403
    ok = {"X-Simwire-Token": server.token}
    assert _status(server.base + "/api/diagrams", ok) == 200
    assert _status(server.base + "/api/diagram?path=../x.yaml", ok) == 404
    assert _status(server.base + "/api/diagram?path=motor_pid.yaml", ok) == 200
