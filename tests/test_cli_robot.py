"""`jpal robot --driver thymio` on a machine without tdmclient: one error line that names the
package's extra as an installed user types it, and no calibration file left behind."""

from __future__ import annotations

import importlib.util
import subprocess
import sys

import pytest

from tests.test_cli import PROJECT_ROOT


@pytest.mark.skipif(importlib.util.find_spec("tdmclient") is not None, reason="tdmclient is installed here")
@pytest.mark.parametrize("args", [["--calibrate"], ["ws://127.0.0.1:1/api/robot"]], ids=["calibrate", "drive"])
def test_thymio_without_tdmclient_names_the_extra_and_writes_no_calibration(tmp_path, args):
    calibration = tmp_path / "thymio.json"
    result = subprocess.run(
        [sys.executable, "-m", "app.cli", "robot", "--driver", "thymio", "--calibration", str(calibration), *args],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=PROJECT_ROOT,
        env={"JPAL_ROBOT_KEY": "a key", "PATH": "/usr/bin:/bin"},
    )
    assert result.returncode == 1
    assert result.stderr.startswith("jpal: error:") and len(result.stderr.splitlines()) == 1, result.stderr
    assert "pip install 'jpal-ha-lab[thymio]'" in result.stderr
    assert not calibration.exists()
