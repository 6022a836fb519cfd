"""`jpal simulate --backend ...` flags: bad ones exit non-zero with one `jpal: error:` line and no
traceback, before any trial runs (the runs against a real Ray: tests/services/test_ray_backend.py)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

# Python refuses to import a module whose sys.modules entry is None: Ray as if not installed.
WITHOUT_RAY = "import sys; sys.modules['ray'] = None; from app.cli import main; main()"

BAD_FLAGS: dict[str, tuple[list[str], str]] = {
    "unknown-backend": (["--backend", "spark"], "'spark' is not one of 'local', 'ray'"),
    "address-with-local": (["--address", "auto"], "'--address': needs --backend ray"),
    "batch-size-with-local": (["--batch-size", "4"], "'--batch-size': needs --backend ray"),
    "batch-size-zero": (["--backend", "ray", "--batch-size", "0"], "--batch-size"),
    "workers-with-ray": (["--backend", "ray", "--workers", "2"], "'--workers': is for --backend local"),
    "address-malformed": (["--backend", "ray", "--address", "head-node"], "must be auto, local, HOST:PORT"),
    "address-bad-port": (["--backend", "ray", "--address", "10.0.0.1:99999"], "'--address'"),
    # Ray resolves 127.0.0.1 to this machine's address: the message names both
    "address-unreachable": (["--backend", "ray", "--address", "127.0.0.1:1"], "cannot reach Ray at "),
    "address-unknown-host": (["--backend", "ray", "--address", "no-such-host.invalid:6379"], "cannot reach Ray"),
}


def one_error_line(result: subprocess.CompletedProcess) -> str:
    assert result.returncode != 0, result.stdout
    assert "Traceback" not in result.stderr
    lines = result.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("jpal: error: "), result.stderr
    return lines[0]


@pytest.mark.parametrize("name", list(BAD_FLAGS))
def test_bad_backend_flags(name, tmp_path):
    args, message = BAD_FLAGS[name]
    out = tmp_path / "trials.csv"
    command = [sys.executable, "-m", "app.cli", "simulate", "--algorithm", "jpal", "--trials", "1", *args]
    result = subprocess.run([*command, "--out", str(out)], capture_output=True, text=True, timeout=120)
    assert message in one_error_line(result)
    assert not out.exists()


def test_ray_backend_without_ray_says_how_to_install_it():
    args = ["simulate", "--algorithm", "jpal", "--trials", "1", "--backend", "ray"]
    result = subprocess.run([sys.executable, "-c", WITHOUT_RAY, *args], capture_output=True, text=True, timeout=120)
    assert "pip install 'jpal-ha-lab[ray]'" in one_error_line(result)


def test_an_unreachable_ray_address_from_the_environment_is_refused_at_once():
    env = {**os.environ, "RAY_ADDRESS": "127.0.0.1:1"}
    command = [sys.executable, "-m", "app.cli", "simulate", "--algorithm", "jpal", "--trials", "1", "--backend", "ray"]
    result = subprocess.run(command, capture_output=True, text=True, timeout=120, env=env)
    line = one_error_line(result)
    assert "cannot reach Ray at " in line and "(from RAY_ADDRESS or the last ray start here)" in line
