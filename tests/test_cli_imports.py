"""`jpal --help` and usage errors answer at once: the command loads torch (and the other slow
libraries) only inside the commands that run something."""

import json
import os
import subprocess
import sys

# pydantic_settings: app.config, which a command imports once it runs (typer itself may load pydantic)
SLOW_LIBRARIES = ("torch", "scipy", "sqlalchemy", "numpy", "fastapi", "babel", "pydantic_settings")
COMMANDS = ([], ["simulate"], ["sweep"], ["serve"], ["link"], ["bot"], ["export"], ["replay"], ["admin", "create-user"])

PROBE = """
import json, sys
from app.cli import main
commands, libraries = json.loads(sys.argv[1]), json.loads(sys.argv[2])
for command in commands:
    sys.argv = ["jpal", *command, "--help"]
    try:
        main()
    except SystemExit as exit:
        assert exit.code == 0, (command, exit.code)
sys.argv = ["jpal", "simulate", "--algorithm", "no-such-learner"]
try:
    main()
except SystemExit as exit:
    assert exit.code == 2, exit.code
print(json.dumps(sorted(name for name in libraries if name in sys.modules)))
"""


def test_help_of_every_command_and_a_usage_error_load_no_slow_library():
    result = subprocess.run(
        [sys.executable, "-c", PROBE, json.dumps(COMMANDS), json.dumps(SLOW_LIBRARIES)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0, result.stderr
    assert "Usage: jpal" in result.stdout
    assert json.loads(result.stdout.splitlines()[-1]) == []


def test_the_reports_module_does_not_load_torch():
    code = "import sys, app.services.analysis.reports; print('torch' in sys.modules)"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "False"


def imported_packages(*args: str) -> set[str]:
    """The top-level packages a fresh ``python ARGS`` imports (from ``-X importtime``'s lines)."""
    result = subprocess.run(
        [sys.executable, "-X", "importtime", *args], capture_output=True, text=True, timeout=120, check=False
    )
    assert result.returncode == 0, result.stderr[-2000:]
    lines = [line for line in result.stderr.splitlines() if line.startswith("import time:")]
    assert lines, result.stderr[-2000:]
    return {line.rsplit("|", 1)[1].strip().partition(".")[0] for line in lines}


def test_jpal_help_run_as_the_entry_point_loads_no_torch_numpy_or_settings():
    packages = imported_packages("-m", "app.cli", "--help")
    assert "typer" in packages  # the probe sees the command's imports
    assert packages.isdisjoint({"torch", "scipy", "numpy", "pydantic_settings", "babel"})


def test_simulate_help_loads_no_web_or_database_library():
    packages = imported_packages("-m", "app.cli", "simulate", "--help")
    assert "typer" in packages
    assert packages.isdisjoint({"fastapi", "starlette", "sqlalchemy", "alembic", "torch", "scipy"})


def test_the_participant_bot_does_not_load_torch():
    packages = imported_packages("-c", "import app.services.simulation.bot")
    assert "httpx" in packages
    assert "torch" not in packages


def test_building_the_web_app_loads_neither_scipy_nor_markdown_it():
    # scipy only for the dashboard's analysis, markdown-it only once a consent text is rendered
    packages = imported_packages("-c", "import app.web.app")
    assert "fastapi" in packages
    assert packages.isdisjoint({"scipy", "markdown_it"})


def test_the_commands_that_only_read_and_write_rows_load_neither_torch_nor_alembic(tmp_path):
    # jpal admin, export and analyse on a migrated database: they used to import the participant
    # services (and torch with them), seconds per call; alembic is only for a database not at head
    env = {name: value for name, value in os.environ.items() if name != "JPAL_DATABASE_URL"}
    env["JPAL_DATA_DIR"] = str(tmp_path)  # its own SQLite file
    first = subprocess.run([sys.executable, "-m", "app.cli", "admin", "list-users"], env=env, capture_output=True)
    assert first.returncode == 0, first.stderr  # migrates the new database
    for command in (["admin", "list-users"], ["export", "--out", str(tmp_path / "out")], ["analyse", "--runs", "1"]):
        result = subprocess.run(
            [sys.executable, "-X", "importtime", "-m", "app.cli", *command],
            env=env,
            capture_output=True,
            text=True,
            timeout=120,
        )
        lines = [line for line in result.stderr.splitlines() if line.startswith("import time:")]
        packages = {line.rsplit("|", 1)[1].strip().partition(".")[0] for line in lines}
        assert "sqlalchemy" in packages, (command, result.stderr[-2000:])  # it did reach the database
        assert packages.isdisjoint({"torch", "alembic"}), command
