"""The README's library example and the module docstring examples run as written."""

import importlib
import re
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
RUNNABLE = ["tgo", "tgo.planner", "tgo.robot", "tgo.scene", "tgo.costs", "tgo.trajectory", "tgo.demos", "tgo.banded"]


def test_readme_library_example(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    text = (ROOT / "README.md").read_text()
    code = re.search(r"## The library in ten lines\n\n```python\n(.*?)```", text, re.S).group(1)
    ns: dict = {}
    exec(code, ns)
    assert bool(ns["result"].collision_free.all()) and bool(ns["chomp"].collision_free.all())


@pytest.mark.parametrize("module", RUNNABLE)
def test_module_docstring_example(module, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    doc = importlib.import_module(module).__doc__
    exec(textwrap.dedent(doc.split("Example::", 1)[1]), {})
