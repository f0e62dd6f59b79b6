"""The README's library example and the module docstring examples run as written."""

import importlib
import re
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
RUNNABLE = [  # the modules whose docstring example is self-contained
    "tgo",
    "tgo.linalg.band_storage",
    "tgo.linalg.banded",
    "tgo.linalg.block_banded",
    "tgo.scene.motionbenchmaker",
    "tgo.viz.blueprint",
    "tgo.robot.spheres.body_spheres",
    "tgo.scene.clearance",
    "tgo.optim.cost_term",
    "tgo.optim.costs",
    "tgo.demos.demonstrations",
    "tgo.demos.provenance",
    "tgo.viz.drawing",
    "tgo.robot.ik",
    "tgo.inputs.files",
    "tgo.inputs.robots",
    "tgo.robot.kinematic_state",
    "tgo.robot.kinematic_tree",
    "tgo.robot.spheres.link_geometry",
    "tgo.optim.metric",
    "tgo.optim.multistart",
    "tgo.robot.packages",
    "tgo.optim.planner",
    "tgo.scene.pointcloud",
    "tgo.linalg.prefix_scan",
    "tgo.robot.spheres.primitive_covers",
    "tgo.viz.rerun_stream",
    "tgo.robot.robot",
    "tgo.scene.scene",
    "tgo.scene.signed_distance",
    "tgo.robot.spheres.k_spheres",
    "tgo.robot.spheres.fit",
    "tgo.viz.sphere_fit_recording",
    "tgo.core.trajectory",
    "tgo.demos.time_alignment",
    "tgo.robot.joint_motions",
    "tgo.robot.pk_chain",
    "tgo.core.rotations",
    "tgo.robot.builtin",
    "tgo.tuning.config",
    "tgo.experiments.disentangle.task",
    "tgo.robot.kinematic_layout",
    "tgo.core.package_data",
    "tgo.robot.urdf",
    "tgo.scene.world",
]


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


def test_readme_api_table_names_exactly_tgo_all():
    """The README's public API table names every entry of ``tgo.__all__``, and no other top-level
    name of the package (a planted extra row or a name dropped from ``__all__`` fails)."""
    import tgo

    text = (ROOT / "README.md").read_text()
    table = re.search(r"Public API \(`tgo.__all__`.*?\n\n(\|.*?)\n\n", text, re.S).group(1)
    first_column = [row.split(" | ")[0] for row in table.splitlines()[2:]]
    named = set()
    for cell in first_column:
        for span in re.findall(r"`([^`]+)`", cell):
            match = re.match(r"(?:tgo\.)?([A-Za-z_]\w*)", span)
            name = match.group(1) if match else ""
            if hasattr(tgo, name) and not isinstance(getattr(tgo, name), type(tgo)):
                named.add(name)
    assert named == set(tgo.__all__)
