"""Start-up: how long the short `jpal` calls take, and which heavy packages each one imports.

    .venv/bin/python benchmarks/startup.py [--runs 5] [--top 8] [--only serve]

Each entry point runs ``--runs`` times in a fresh Python process; the table gives the median wall
seconds of the whole process (interpreter start included) and the heavy packages found in
``sys.modules`` when it exits. The entry points:

- ``jpal --help``, ``jpal simulate --help``, ``jpal bot --help``: the real command;
- ``jpal simulate, 1 trial``: the real command (one conservative JPAL-HA trial, no progress bar),
  so its time includes the trial;
- ``simulate's imports``: every module that command had imported, imported again in a fresh
  process in the same order, without running anything (the import cost alone);
- ``jpal bot's imports``: ``app.cli`` and ``app.services.simulation.bot`` (the participant bot the command
  runs against a server), imported without playing;
- ``jpal serve, app built``: the real command with ``uvicorn.run`` replaced by a no-op, on a
  SQLite file already migrated by an uncounted first run: imports, the at-head migration check and
  ``create_app``, but no server.

Then, for each entry point, one more run under ``python -X importtime``: the top-level packages
whose modules took the most import time (their own time, summed, so that nothing counts twice) and
the slowest single modules. It prints numbers and asserts nothing.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

HEAVY = (
    "torch",
    "scipy",
    "numpy",
    "pandas",
    "pyarrow",
    "sqlalchemy",
    "alembic",
    "fastapi",
    "starlette",
    "uvicorn",
    "jinja2",
    "ray",
    "markdown_it",
    "babel",
    "playwright",
    "matplotlib",
    "statsmodels",
    "scikit_posthocs",
    "argon2",
    "httpx",
    "prometheus_client",
    "gymnasium",
    "pydantic",
    "tqdm",
)

# Runs `jpal ARGS...` in this process and, at exit, writes the names in sys.modules to the file
# named by JPAL_STARTUP_MODULES (stdout stays the command's).
CLI_PROBE = """
import atexit, json, os, sys
atexit.register(lambda: open(os.environ["JPAL_STARTUP_MODULES"], "w").write(json.dumps(list(sys.modules))))
if os.environ.get("JPAL_STARTUP_NO_SERVER"):
    import uvicorn
    uvicorn.run = lambda *args, **kwargs: None
sys.argv = ["jpal", *sys.argv[1:]]
from app.cli import main
main()
"""

# Imports the modules listed in the JSON file named by JPAL_STARTUP_IMPORTS, in order.
IMPORT_PROBE = """
import atexit, importlib, json, os, sys
atexit.register(lambda: open(os.environ["JPAL_STARTUP_MODULES"], "w").write(json.dumps(list(sys.modules))))
for name in json.load(open(os.environ["JPAL_STARTUP_IMPORTS"])):
    try:
        importlib.import_module(name)
    except Exception:
        pass  # a name that is only an alias, or a module that cannot be imported on its own
"""

SIMULATE_ONE = ["simulate", "--algorithm", "jpal-ha", "--trials", "1", "--no-progress", "--format", "json"]


@dataclass(frozen=True)
class EntryPoint:
    name: str
    argv: list[str]  # after the interpreter
    env: dict[str, str]


@dataclass
class Measured:
    median_s: float
    heavy: list[str]
    modules: list[str]


def run_once(entry: EntryPoint, scratch: Path, importtime: bool = False) -> tuple[float, list[str], str]:
    """Wall seconds, the names in sys.modules at exit, and stderr."""
    modules_file = scratch / "modules.json"
    env = {**os.environ, **entry.env, "JPAL_STARTUP_MODULES": str(modules_file)}
    flags = ["-X", "importtime"] if importtime else []
    started = time.perf_counter()
    done = subprocess.run(  # nosec B603 # our own interpreter and arguments
        [sys.executable, *flags, *entry.argv], env=env, capture_output=True, text=True, check=False
    )
    seconds = time.perf_counter() - started
    if done.returncode != 0:
        raise SystemExit(f"{entry.name} failed ({done.returncode}):\n{done.stderr[-2000:]}")
    return seconds, json.loads(modules_file.read_text()), done.stderr


def measure(entry: EntryPoint, runs: int, scratch: Path) -> Measured:
    times, modules = [], []
    for _ in range(runs):
        seconds, modules, _stderr = run_once(entry, scratch)
        times.append(seconds)
    present = {name.partition(".")[0] for name in modules}
    return Measured(statistics.median(times), [name for name in HEAVY if name in present], modules)


def import_costs(stderr: str) -> tuple[dict[str, float], list[tuple[float, str]]]:
    """From ``-X importtime``'s lines: own seconds summed per top-level package, and per module."""
    per_package: dict[str, float] = defaultdict(float)
    per_module: list[tuple[float, str]] = []
    for line in stderr.splitlines():
        if not line.startswith("import time:") or "self [us]" in line:
            continue
        own, _cumulative, name = line.removeprefix("import time:").split("|")
        module = name.strip()
        seconds = int(own) / 1e6
        per_package[module.partition(".")[0]] += seconds
        per_module.append((seconds, module))
    return dict(per_package), sorted(per_module, reverse=True)


def entry_points(scratch: Path, data_dir: Path) -> list[EntryPoint]:
    cli = ["-c", CLI_PROBE]
    (scratch / "bot.json").write_text(json.dumps(["app.cli", "app.services.simulation.bot"]))
    serve_env = {"JPAL_DATA_DIR": str(data_dir), "JPAL_DATABASE_URL": "", "JPAL_STARTUP_NO_SERVER": "1"}
    return [
        EntryPoint("jpal --help", [*cli, "--help"], {}),
        EntryPoint("jpal simulate --help", [*cli, "simulate", "--help"], {}),
        EntryPoint("jpal bot --help", [*cli, "bot", "--help"], {}),
        EntryPoint("jpal simulate, 1 trial", [*cli, *SIMULATE_ONE], {}),
        EntryPoint("simulate's imports", ["-c", IMPORT_PROBE], {"JPAL_STARTUP_IMPORTS": str(scratch / "trial.json")}),
        EntryPoint("jpal bot's imports", ["-c", IMPORT_PROBE], {"JPAL_STARTUP_IMPORTS": str(scratch / "bot.json")}),
        EntryPoint("jpal serve, app built", [*cli, "serve", "--port", "8999"], serve_env),
        # the data commands, on the same (already migrated, empty) database
        EntryPoint("jpal admin list-users", [*cli, "admin", "list-users"], serve_env),
        EntryPoint("jpal export --out", [*cli, "export", "--out", str(scratch / "export")], serve_env),
    ]


def main() -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--runs", type=int, default=5, help="fresh processes per entry point")
    parser.add_argument("--top", type=int, default=8, help="packages and modules listed per entry point")
    parser.add_argument("--only", default="", help="only the entry points whose name contains this")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="jpal-startup-") as tmp:
        scratch, data_dir = Path(tmp), Path(tmp) / "data"
        data_dir.mkdir()
        entries = entry_points(scratch, data_dir)
        by_name = {entry.name: entry for entry in entries}
        # the trial's modules, for the replay; and the serve database migrated once, uncounted
        (scratch / "trial.json").write_text(json.dumps(run_once(by_name["jpal simulate, 1 trial"], scratch)[1]))
        run_once(by_name["jpal serve, app built"], scratch)
        entries = [entry for entry in entries if args.only in entry.name]
        print(f"Python {sys.version.split()[0]}, {args.runs} runs each, median wall seconds of the whole process")
        print("| entry point | median s | heavy packages imported |")
        print("|---|---|---|")
        for entry in entries:
            measured = measure(entry, args.runs, scratch)
            print(f"| {entry.name} | {measured.median_s:.2f} | {', '.join(measured.heavy) or '-'} |", flush=True)
        print()
        for entry in entries:
            _seconds, _modules, stderr = run_once(entry, scratch, importtime=True)
            per_package, per_module = import_costs(stderr)
            packages = sorted(per_package.items(), key=lambda item: -item[1])[: args.top]
            total = sum(per_package.values())
            print(f"{entry.name}: imports {total:.2f} s under -X importtime")
            print("  packages: " + ", ".join(f"{name} {seconds:.2f}" for name, seconds in packages))
            print("  modules:  " + ", ".join(f"{name} {seconds:.2f}" for seconds, name in per_module[: args.top]))


if __name__ == "__main__":
    main()
