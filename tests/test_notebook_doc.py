"""docs/notebook.md runs as written: every ```python block, in a notebook's way (one namespace,
block after block, ``__name__ == "__main__"``) and saved as a script (``python example.py``, where
``workers=2`` starts spawned worker processes that import the script again)."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from app.services.data import bundle
from app.services.data import files as data_exports
from tests.services.played_study import played_study

DOC = Path(__file__).resolve().parents[1] / "docs" / "notebook.md"
BLOCKS = re.findall(r"```python\n(.*?)```", DOC.read_text(encoding="utf-8"), re.S)


@pytest.fixture(scope="module")
def example_files(tmp_path_factory, fresh_database) -> Path:
    """The files the examples read: a study bundle and its Parquet tables, in the working folder."""
    folder = tmp_path_factory.mktemp("notebook")
    with played_study(folder, fresh_database) as played:
        played.play("jpal-ha", seed=3, mistakes=0.2, max_answers=12)
        factory = played.manager.session_factory
        bundle.write_bundle_file(factory, folder / "study-1-bundle.zip", 1)
        list(data_exports.run_export(factory, 1, folder / "tables", None, None, parquet=True))
    return folder


def test_the_doc_has_the_examples():
    assert len(BLOCKS) >= 2 and any("workers=2" in block for block in BLOCKS)


@pytest.mark.subprocess  # the examples start worker processes
def test_every_block_runs_as_a_notebook_runs_it(example_files, monkeypatch):
    monkeypatch.chdir(example_files)
    namespace: dict[str, object] = {"__name__": "__main__"}
    for block in BLOCKS:
        exec(compile(block, str(DOC), "exec"), namespace)  # nosec B102 # our own doc's code
    low, high = namespace["low"], namespace["high"]  # the interval the comment promises
    assert isinstance(low, float) and isinstance(high, float) and low < high


@pytest.mark.subprocess
def test_the_blocks_run_as_one_script_with_worker_processes(example_files):
    script = example_files / "example.py"
    script.write_text("\n\n".join(BLOCKS), encoding="utf-8")
    ran = subprocess.run(
        [sys.executable, str(script)], cwd=example_files, capture_output=True, text=True, timeout=900, check=False
    )
    assert ran.returncode == 0, ran.stderr[-3000:]
    assert "BrokenProcessPool" not in ran.stderr and "bootstrapping phase" not in ran.stderr
