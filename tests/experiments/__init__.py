"""Tests of the scripts in experiments/table2, each loaded from its file as a module."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType

import pytest

SCRIPTS = Path(__file__).resolve().parents[2] / "experiments" / "table2"


def load_script(name: str, monkeypatch: pytest.MonkeyPatch | None = None) -> ModuleType:
    """``experiments/table2/<name>.py`` as a module.

    With ``monkeypatch`` its folder is on ``sys.path`` for the test, so that its imports of
    its sibling scripts resolve as when it runs as a script.
    """
    if monkeypatch is not None:
        monkeypatch.syspath_prepend(str(SCRIPTS))
    spec = importlib.util.spec_from_file_location(name, SCRIPTS / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
