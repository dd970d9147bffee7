"""Start-up cost of the CLI: wall and CPU time of short commands, best of N.

Each command runs in a fresh interpreter (``python -m simwire.cli ...``), so what is
measured is what a user pays before the first step: interpreter start, imports, diagram
compilation.  Times are printed as ratios against a bare interpreter (``python -c pass``)
measured in the same process, so machines and load cancel out.

Usage::

    python benchmarks/startup_cost.py [--repeat 5]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time

COMMANDS = {
    "bare interpreter": ["-c", "pass"],
    "run motor_pid": ["-m", "simwire.cli", "run", "motor_pid", "-q", "--set", "time.stop=0.001",
                      "-o", "{out}"],
    "check exo_cascade": ["-m", "simwire.cli", "check", "diagrams/exo_cascade.yaml"],
    "tune --help": ["-m", "simwire.cli", "tune", "--help"],
    "blocks": ["-m", "simwire.cli", "blocks"],
}


def measure(args: list[str], repeat: int) -> tuple[float, float]:
    """Best wall and best CPU (user + system of the child) over ``repeat`` runs, in s."""
    best_wall = best_cpu = float("inf")
    for _ in range(repeat):
        with tempfile.TemporaryDirectory() as out:
            argv = [sys.executable] + [a.format(out=os.path.join(out, "r")) for a in args]
            start = time.perf_counter()
            proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
            # os.wait4 gives this child's own rusage, not the sum over every child so far
            _, status, usage = os.wait4(proc.pid, 0)
            wall = time.perf_counter() - start
            if os.waitstatus_to_exitcode(status) != 0:
                raise SystemExit(f"{' '.join(argv)} failed: {proc.stderr.read().decode()}")
            proc.stderr.close()
        best_wall = min(best_wall, wall)
        best_cpu = min(best_cpu, usage.ru_utime + usage.ru_stime)
    return best_wall, best_cpu


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    opts = parser.parse_args()
    base_wall, base_cpu = measure(COMMANDS["bare interpreter"], opts.repeat)
    print(f"{'command':<20} {'wall s':>8} {'cpu s':>8} {'wall/bare':>10} {'cpu/bare':>9}")
    for name, args in COMMANDS.items():
        wall, cpu = (base_wall, base_cpu) if name == "bare interpreter" else measure(args, opts.repeat)
        print(f"{name:<20} {wall:8.3f} {cpu:8.3f} {wall / base_wall:10.1f} {cpu / base_cpu:9.1f}")


if __name__ == "__main__":
    main()
