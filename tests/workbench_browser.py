"""Helpers of the workbench browser tests and benchmark: the real server in a thread, headless
Debian chromium driven by Selenium.  Nothing here is imported by simwire itself."""

from __future__ import annotations

import importlib.util
import shutil
import threading
import time
from pathlib import Path

CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome", "chrome")
INSTALL_BROWSER = "apt-get install chromium chromium-driver"
INSTALL_SELENIUM = "pip install selenium"
TOKEN = "workbench-test-token-0123456789"


def missing() -> str | None:
    """Why the browser tests cannot run here (the command to run), or None."""
    if importlib.util.find_spec("selenium") is None:
        return f"selenium is not installed: {INSTALL_SELENIUM}"
    if chromium_binary() is None:
        return f"chromium is not installed: {INSTALL_BROWSER}"
    if shutil.which("chromedriver") is None:
        return f"chromedriver is not installed: {INSTALL_BROWSER}"
    try:
        if importlib.util.find_spec("simwire.workbench.server") is None:
            return "simwire.workbench.server is not there yet"
        import simwire.workbench.server  # noqa: F401 - aiohttp and friends importable too
    except ImportError as exc:
        return f"simwire.workbench.server is not importable ({exc}): pip install -e '.[workbench]'"
    return None


def chromium_binary() -> str | None:
    for name in CHROMIUM_NAMES:
        found = shutil.which(name)
        if found:
            return found
    return None


class Server:
    """The real workbench (simwire.workbench.server.serve) on 127.0.0.1, port 0, in a thread."""

    def __init__(self, folder, token=TOKEN, timeout=30.0):
        from simwire.workbench.server import serve
        self.folder = Path(folder)
        self.token = token
        self.url = None
        ready = threading.Event()

        def on_ready(url):
            self.url = url
            ready.set()

        self.error = None

        def target():
            try:
                serve(str(folder), host="127.0.0.1", port=0, open_browser=False, token=token, ready=on_ready)
            except BaseException as exc:  # noqa: BLE001 - reported by the waiting side
                self.error = exc
                ready.set()

        self.thread = threading.Thread(target=target, name="simwire-workbench", daemon=True)
        self.thread.start()
        if not ready.wait(timeout) or self.url is None:
            raise RuntimeError(f"the workbench did not start: {self.error!r}")
        self.base = self.url.split("/?", 1)[0]

    def api(self, path, body=None, token=True):
        """JSON answer of one API call (plain urllib, header token)."""
        import json
        import urllib.request
        headers = {"Content-Type": "application/json"}
        if token:
            headers["X-Simwire-Token"] = self.token
        data = None if body is None else json.dumps(body).encode()
        req = urllib.request.Request(self.base + path, data=data, headers=headers,
                                     method="GET" if body is None else "POST")
        with urllib.request.urlopen(req, timeout=60) as resp:
            return json.loads(resp.read())


def make_driver(width=1500, height=1150):
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service
    options = webdriver.ChromeOptions()
    options.binary_location = chromium_binary()
    for arg in ("--headless=new", "--no-sandbox", "--disable-dev-shm-usage", "--disable-gpu",
                f"--window-size={width},{height}", "--force-device-scale-factor=1", "--no-first-run",
                "--disable-extensions", "--disable-background-networking"):
        options.add_argument(arg)
    service = Service(executable_path=shutil.which("chromedriver"))
    driver = webdriver.Chrome(service=service, options=options)
    driver.set_window_size(width, height)
    return driver


def wait_for(driver, condition, timeout=30.0, what="condition"):
    """Poll ``condition(driver)`` until truthy (its value returned) or fail naming ``what``."""
    end = time.monotonic() + timeout
    last = None
    while time.monotonic() < end:
        try:
            value = condition(driver)
            if value:
                return value
        except Exception as exc:  # noqa: BLE001 - stale elements while the page redraws
            last = exc
        time.sleep(0.05)
    errors = driver.execute_script("return document.getElementById('error-bar')?.textContent || ''")
    raise AssertionError(f"timed out waiting for {what} (last: {last!r}; page error bar: {errors!r})")


def open_page(driver, server, diagram="motor_pid.yaml"):
    from urllib.parse import quote
    driver.get(f"{server.url}&diagram={quote(diagram)}")
    wait_for(driver, lambda d: d.execute_script("return document.body.dataset.ready === '1'"), what="page ready")
    wait_for(driver, lambda d: d.execute_script("return document.body.dataset.diagram") == diagram,
             what=f"diagram {diagram} open")


def run_and_wait(driver, timeout=60.0):
    """Press Run, wait for the ``done`` rendered; ``(status, run id)``."""
    before = driver.execute_script("return document.getElementById('run-status').dataset.run || ''")
    driver.find_element("css selector", "#tabs button[data-tab=run]").click()
    driver.find_element("id", "run-button").click()
    wait_for(driver, lambda d: d.execute_script(
        "const s = document.getElementById('run-status');"
        "return s.dataset.run && s.dataset.run !== arguments[0] && s.dataset.renderedAt "
        "&& ['completed', 'interrupted', 'failed'].includes(s.dataset.status)", before),
        timeout=timeout, what="the run's done event")
    return driver.execute_script(
        "const s = document.getElementById('run-status'); return [s.dataset.status, s.dataset.run]")
