"""The workbench page in headless chromium: page load and a 5 s motor_pid run fully plotted.

Starts the real server (simwire.workbench.server.serve, 127.0.0.1, port 0) over a temporary
folder holding a copy of ``diagrams/motor_pid.yaml``, opens the page with Selenium and
measures, in the page's own clock (``performance.now()``):

- page load: from the navigation to the diagram list and motor_pid's drawing shown
  (``document.body.dataset.readyAt``);
- run: from pressing Run (``dataset.runStartedAt``) to the final ``done`` rendered -- the
  last ``data`` plotted in every scope, the metrics shown, two animation frames painted
  (``dataset.renderedAt``); the run itself (50,000 rk4 steps) is part of it.

Each is printed with its ratio to the 2 s target (ratio < 1: within it).  The first run
also compiles the diagram (the code cache is private to this process), so the best and the
median over ``--repeat`` runs are printed separately from the first.

    python -m benchmarks.workbench [--repeat 5]

Needs ``apt-get install chromium chromium-driver``, ``pip install selenium`` and the
workbench extra (aiohttp, ruamel.yaml).
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
TARGET_S = 2.0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeat", type=int, default=5, help="runs measured (default 5)")
    args = parser.parse_args(argv)
    os.environ.setdefault("SIMWIRE_CACHE", tempfile.mkdtemp(prefix="simwire-bench-cache-"))
    sys.path.insert(0, str(REPO / "tests"))
    import workbench_browser as wb
    why = wb.missing()
    if why:
        print(f"benchmarks.workbench: skipped: {why}")
        return 0
    folder = Path(tempfile.mkdtemp(prefix="simwire-bench-workbench-"))
    shutil.copy(REPO / "diagrams" / "motor_pid.yaml", folder / "motor_pid.yaml")
    server = wb.Server(folder)
    driver = wb.make_driver()
    try:
        loads, api_times = [], None
        for _ in range(3):
            wb.open_page(driver, server)
            loads.append(float(driver.execute_script("return document.body.dataset.readyAt")) / 1000)
            if api_times is None:  # where the cold load goes: the server's answers
                api_times = driver.execute_script(
                    "return performance.getEntriesByType('resource').map(e => "
                    "[e.name.replace(location.origin, '').split('?')[0] + (e.name.includes('path=') ? '?path=...' : ''), "
                    "e.duration / 1000])")
        runs = []
        for _ in range(max(1, args.repeat) + 1):
            status, _ = wb.run_and_wait(driver, timeout=120)
            if status != "completed":
                raise SystemExit(f"benchmarks.workbench: the run ended {status}")
            t0, t1 = driver.execute_script(
                "const b = document.body.dataset; return [Number(b.runStartedAt), Number(b.renderedAt)]")
            runs.append((t1 - t0) / 1000)
        points = driver.execute_script(
            "return [...document.querySelectorAll('#scopes .scope')].map(s => s.dataset.points).join(', ')")
    finally:
        driver.quit()
    first, rest = runs[0], runs[1:]
    print(f"simwire workbench in headless chromium ({os.cpu_count()} cores), target {TARGET_S:g} s")
    row = lambda what, s: print(f"  {what:<44} {s:7.3f} s   ratio {s / TARGET_S:5.2f}")  # noqa: E731
    row("page load (first, cold)", loads[0])
    for name, seconds in api_times or ():
        if seconds > 0.05:
            print(f"    of which {name:<38} {seconds:7.3f} s")
    row(f"page load (best of {len(loads) - 1} reloads)", min(loads[1:]))
    row("Run -> done rendered, first run (compiles)", first)
    row(f"Run -> done rendered, best of {len(rest)}", min(rest))
    row(f"Run -> done rendered, median of {len(rest)}", statistics.median(rest))
    print(f"  points per scope in the last frame: {points}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
