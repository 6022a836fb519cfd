"""`jpal --help` and usage errors answer at once: the command loads torch (and the other slow
libraries) only inside the commands that run something."""

import json
import subprocess
import sys

SLOW_LIBRARIES = ("torch", "scipy", "sqlalchemy", "numpy")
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
    code = "import sys, app.services.reports; print('torch' in sys.modules)"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "False"
