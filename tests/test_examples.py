"""The README's library example and the module docstring examples run as written."""

import importlib
import re
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
RUNNABLE = ["tgo", "tgo.planner", "tgo.robot", "tgo.scene", "tgo.costs", "tgo.trajectory", "tgo.demos", "tgo.banded", "tgo.ik", "tgo.spheres"]


def test_readme_library_example(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    text = (ROOT / "README.md").read_text()
    code = re.search(r"## The library in ten lines\n\n```python\n(.*?)```", text, re.S).group(1)
    ns: dict = {}
    exec(code, ns)
    assert bool(ns["result"].collision_free.all()) and bool(ns["chomp"].collision_free.all())


def literal_blocks(doc: str) -> list[str]:
    """The reST literal blocks of a docstring: the indented lines after each line ending in '::'."""
    blocks, current, inside = [], [], False
    for line in doc.splitlines():
        if inside and line.strip() and not line.startswith(" "):
            blocks.append("\n".join(current))
            current, inside = [], False
        if inside:
            current.append(line)
        elif line.rstrip().endswith("::"):
            inside = True
    if current:
        blocks.append("\n".join(current))
    return [textwrap.dedent(b) for b in blocks]


@pytest.mark.parametrize("module", RUNNABLE)
def test_module_docstring_example(module, tmp_path, monkeypatch):
    """Every example block of the module docstring runs, in order, in one namespace."""
    monkeypatch.chdir(tmp_path)
    doc = importlib.import_module(module).__doc__
    blocks = literal_blocks(doc)
    assert blocks and "Example::" in doc
    ns: dict = {}
    for code in blocks:
        exec(code, ns)
