"""``tgo tune``: avoiding demonstrations of one's own, the outputs, the round trip through
``tgo plan --config tuned.yaml``, resume, cross-validation, contexts and bad input.

The avoiding demonstrations here are the shipped planar avoidance set's, written out as the
files a user has (one CSV per demonstration, one obstacle YAML per scene, a listing); the
budgets are tiny (what is checked is the plumbing, not the quality of the tuning, which
``tests/test_tuning_examples.py`` checks)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
import yaml

import tgo
from tgo import cli
from tgo.tuning.avoidance import AvoidanceSet
from tgo.cli.tune import OUTPUT_FILES

GUIDE = ["--robot", "planar3", "--demos", str(tgo.data_path("planar_demos.npz")), "--smooth", "3", "--waypoints", "40"]
BUDGET = ["--popsize", "3", "--generations", "2"]


def run(argv, capsys):
    code = cli.main([str(a) for a in argv])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def write_listing(folder, rows=(0, 1, 2, 3), split=True, contexts=None, **entry_extra):
    """The planar avoidance set's demonstrations ``rows`` as CSV files, their scenes as YAML files
    and a listing ``avoiding.yaml`` in ``folder``; returns the listing's path."""
    data = AvoidanceSet.load(tgo.data_path("planar_avoidance.npz"))
    robot = tgo.Robot.builtin("planar3")
    folder.mkdir(parents=True, exist_ok=True)
    entries = []
    for k, i in enumerate(rows):
        q = data.demos[i]
        t = np.linspace(0.0, 2.0, len(q))
        np.savetxt(folder / f"avoid_{i}.csv", np.hstack([t[:, None], q]), delimiter=",",
                   header="time," + ",".join(robot.joint_names), comments="", fmt="%.17g")
        valid = data.radii[i] >= 0
        scene = {"units": "m", "spheres": [{"name": f"circle{j}", "center": c.tolist(), "radius": float(r)}
                                           for j, (c, r) in enumerate(zip(data.centers[i][valid], data.radii[i][valid]))]}
        (folder / f"scene_{i}.yaml").write_text(yaml.safe_dump(scene))
        entry = {"demo": f"avoid_{i}.csv", "obstacles": [f"scene_{i}.yaml"]}
        if split:
            entry["split"] = "train" if k % 2 == 0 else "heldout"
        if contexts is not None:
            entry["context"] = [float(contexts[k])]
        entries.append({**entry, **entry_extra})
    path = folder / "avoiding.yaml"
    path.write_text(yaml.safe_dump({"demonstrations": entries}, sort_keys=False))
    return path


@pytest.fixture(scope="module")
def fast_config(tmp_path_factory):
    path = tmp_path_factory.mktemp("config") / "fast.yaml"
    path.write_text("iterations: 30\nsubsamples: 2\n")
    return path


@pytest.fixture(scope="module")
def tuned(tmp_path_factory, fast_config):
    """One small tgo tune run: its listing, output folder, stdout and stderr."""
    folder = tmp_path_factory.mktemp("tune")
    listing = write_listing(folder / "data")
    out = folder / "out"
    code = cli.main([str(a) for a in ["tune", *GUIDE, "--avoiding", listing, "--config", fast_config, *BUDGET,
                                      "--out", out, "--quiet"]])
    assert code == cli.EXIT_OK
    return listing, out


def test_tune_writes_every_output(tuned):
    listing, out = tuned
    assert {p.name for p in out.iterdir()} == set(OUTPUT_FILES) | {"checkpoint.json"}
    m = json.loads((out / "metrics.json").read_text())
    for key in ("train_L", "train_L_default", "heldout_L", "heldout_L_default", "ratio_heldout", "history", "on_bound",
                "sensitivity", "per_demo", "search", "widenings"):
        assert key in m, key
    assert m["heldout"] == "split" and m["avoiding"]["train"] == ["avoid_0", "avoid_2"]
    assert len(m["history"]["L_history"]) == m["generations"] >= 2
    # L of the tuned settings on both splits is the sum of the per-demonstration values
    per = {d["name"]: d for d in m["per_demo"]}
    assert m["train_L"] == pytest.approx(per["avoid_0"]["L_tuned"] + per["avoid_2"]["L_tuned"], rel=1e-12)
    assert m["heldout_L_default"] == pytest.approx(per["avoid_1"]["L_default"] + per["avoid_3"]["L_default"], rel=1e-12)
    # the default is what tgo plan uses without --config
    assert m["default"] == {"smooth": 1.0, "obs": 1000.0, "demo": 1.0, "man": 0.0, "min_margin": 0.03, "margin_scale": 1.0}
    for name in m["search"]["initial"]["parameters"]:
        assert m["sensitivity"][name]["verdict"] in tgo.tuning.report.VERDICTS
    with np.load(out / "plans.npz", allow_pickle=False) as f:
        assert f["tuned"].shape == f["demos"].shape == f["default"].shape == (4, 40, 3)
        assert [str(n) for n in f["names"]] == ["avoid_0", "avoid_1", "avoid_2", "avoid_3"]
    from tgo.viz.recording import read_recording

    entities = set(read_recording(out / "tuning.rrd")["entities"])
    assert {"world/train/avoid_0/demonstration", "world/heldout/avoid_3/tuned", "world/heldout/avoid_3/default",
            "world/train/avoid_2/scene/sphere"} <= entities


def test_tgo_plan_with_tuned_yaml_plans_with_exactly_the_tuned_values(tuned, tmp_path, capsys):
    listing, out = tuned
    m = json.loads((out / "metrics.json").read_text())
    cfg = tgo.PlannerConfig.from_mapping(yaml.safe_load((out / "tuned.yaml").read_text()))
    for name, value in m["tuned"].items():  # the values themselves, bit for bit
        got = getattr(cfg.weights, name) if name in tgo.optim.planner_config.TERM_NAMES else getattr(cfg, name)
        assert got == value, name
    assert cfg.iterations == 30 and cfg.subsamples == 2  # the base config's settings are kept
    with np.load(out / "plans.npz", allow_pickle=False) as f:
        demos, plans = f["demos"], f["tuned"]
    for i in (1, 2):  # a held-out and a training demonstration: the same plan as the tuner's
        q = demos[i]
        code, stdout, stderr = run(["plan", *GUIDE, "--obstacles", listing.parent / f"scene_{i}.yaml", "--config",
                                    out / "tuned.yaml", "--start", *map(repr, q[0].tolist()), "--goal",
                                    *map(repr, q[-1].tolist()), "--out", tmp_path / f"plan{i}", "--quiet"], capsys)
        assert code in (cli.EXIT_OK, cli.EXIT_COLLISION), stderr
        with np.load(tmp_path / f"plan{i}" / "trajectory.npz", allow_pickle=False) as f:
            np.testing.assert_allclose(f["waypoints"], plans[i], atol=1e-8)
        pm = json.loads((tmp_path / f"plan{i}" / "metrics.json").read_text())
        assert pm["planner"]["weights"] == {n: m["tuned"][n] for n in tgo.optim.planner_config.TERM_NAMES}


def test_rerun_resumes_from_the_checkpoint(tuned, fast_config, capsys):
    listing, out = tuned
    before = json.loads((out / "metrics.json").read_text())
    code, stdout, stderr = run(["tune", *GUIDE, "--avoiding", listing, "--config", fast_config, *BUDGET, "--out", out,
                                "--quiet"], capsys)
    assert code == cli.EXIT_OK, stderr
    after = json.loads((out / "metrics.json").read_text())
    assert after["resumed_from"] == before["generations"] and after["tuned"] == before["tuned"]
    # another budget keeps the checkpoint; another search does not fit it: exit 2, the checkpoint kept
    code, stdout, stderr = run(["tune", *GUIDE, "--avoiding", listing, "--config", fast_config, "--popsize", "4",
                                "--generations", "2", "--out", out, "--quiet"], capsys)
    assert code == cli.EXIT_INPUT and "checkpoint" in stderr and len(stderr.strip().splitlines()) == 1


def test_cross_validation_without_a_split(tmp_path, fast_config, capsys):
    listing = write_listing(tmp_path / "data", rows=(0, 1, 2, 3), split=False)
    out = tmp_path / "out"
    code, stdout, stderr = run(["tune", *GUIDE, "--avoiding", listing, "--config", fast_config, *BUDGET,
                                "--folds", "2", "--out", out, "--quiet"], capsys)
    assert code == cli.EXIT_OK, stderr
    m = json.loads((out / "metrics.json").read_text())
    assert m["heldout"] == "cross-validation"
    assert m["cross_validation"]["folds"] == [["avoid_0", "avoid_2"], ["avoid_1", "avoid_3"]]
    # held-out L: each demonstration planned with the settings tuned without it
    assert m["heldout_L"] == pytest.approx(sum(m["cross_validation"]["heldout_L_per_demo"]), rel=1e-12)
    assert (out / "checkpoint_fold0.json").is_file() and (out / "checkpoint_fold1.json").is_file()
    assert m["avoiding"]["train"] == ["avoid_0", "avoid_1", "avoid_2", "avoid_3"]  # tuned.yaml: from all of them


def test_contexts_condition_each_plan_on_its_demonstration(tmp_path, fast_config, capsys):
    demos = tgo.Demonstrations.load(tgo.data_path("planar_demos.npz"))
    contexts = np.linspace(0.0, 1.0, demos.num_demos)[:, None]
    guide = tmp_path / "guide.npz"
    tgo.Demonstrations(demos.trajectories, contexts).save(guide)
    listing = write_listing(tmp_path / "data", rows=(0, 1, 2, 3), contexts=[0.2, 0.4, 0.6, 0.9])
    argv = ["--robot", "planar3", "--demos", guide, "--smooth", "3", "--waypoints", "40", "--bandwidth", "0.2"]
    out = tmp_path / "out"
    code, stdout, stderr = run(["tune", *argv, "--avoiding", listing, "--config", fast_config, *BUDGET, "--out", out,
                                "--quiet"], capsys)
    assert code == cli.EXIT_OK, stderr
    with np.load(out / "plans.npz", allow_pickle=False) as f:
        demo, plan = f["demos"][3], f["tuned"][3]
    code, _, stderr = run(["plan", *argv, "--context", "0.9", "--obstacles", listing.parent / "scene_3.yaml", "--config",
                           out / "tuned.yaml", "--start", *map(repr, demo[0].tolist()), "--goal",
                           *map(repr, demo[-1].tolist()), "--out", tmp_path / "plan", "--quiet"], capsys)
    assert code in (cli.EXIT_OK, cli.EXIT_COLLISION), stderr
    with np.load(tmp_path / "plan" / "trajectory.npz", allow_pickle=False) as f:
        np.testing.assert_allclose(f["waypoints"], plan, atol=1e-8)
    # an entry without its context, against a contextual guide
    bad = write_listing(tmp_path / "bad", rows=(0, 1))
    code, _, stderr = run(["tune", *argv, "--avoiding", bad, "--out", tmp_path / "bad_out"], capsys)
    assert code == cli.EXIT_INPUT and "carry 1-D contexts" in stderr and "entry 0" in stderr


def _bad(tmp_path, edit):
    listing = write_listing(tmp_path / "data")
    doc = yaml.safe_load(listing.read_text())
    edit(doc, listing.parent)
    listing.write_text(yaml.safe_dump(doc, sort_keys=False))
    return listing


def _no_scene(doc, folder):
    del doc["demonstrations"][2]["obstacles"]


def _through_its_obstacle(doc, folder):  # scene 2's circle moved onto the demonstration's own path
    data = AvoidanceSet.load(tgo.data_path("planar_avoidance.npz"))
    robot = tgo.Robot.builtin("planar3")
    ee = robot.end_effector(torch.as_tensor(data.demos[2]))[0][20]
    (folder / "scene_2.yaml").write_text(yaml.safe_dump({"spheres": [{"name": "ball", "center": ee.tolist(), "radius": 0.1}]}))


def _other_joint_count(doc, folder):
    q = np.loadtxt(folder / "avoid_3.csv", delimiter=",", skiprows=1)
    np.savetxt(folder / "avoid_3.csv", q[:, :3], delimiter=",", header="time,a,b", comments="")


def _no_heldout(doc, folder):
    for e in doc["demonstrations"]:
        e["split"] = "train"


@pytest.mark.parametrize("edit, message", [
    (_no_scene, "entry 2 ('avoid_2'): the demonstration avoid_2.csv has no scene"),
    (_through_its_obstacle, "entry 2 ('avoid_2'): the demonstration avoid_2.csv passes"),
    (_other_joint_count, "entry 3 ('avoid_3'): demonstration CSV:"),
    (_no_heldout, "no entry has split 'heldout'"),
])
def test_bad_input_exits_2_with_one_line_and_no_output(tmp_path, capsys, edit, message):
    listing = _bad(tmp_path, edit)
    out = tmp_path / "out"
    code, stdout, stderr = run(["tune", *GUIDE, "--avoiding", listing, *BUDGET, "--out", out], capsys)
    assert code == cli.EXIT_INPUT, stderr
    lines = [l for l in stderr.splitlines() if l.strip()]
    assert len(lines) == 1 and message in lines[0] and str(listing) in lines[0], stderr
    assert "Traceback" not in stderr and not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["data"]  # no staging folder either
    if edit is _through_its_obstacle:
        assert "more than the tolerance 2 cm" in lines[0]
        tolerance = float(lines[0].split("passes ")[1].split(" cm")[0]) / 100 + 0.01
        code, _, stderr = run(["tune", *GUIDE, "--avoiding", listing, *BUDGET, "--penetration-tolerance",
                               repr(tolerance), "--no-heldout", "--iterations", "3", "--out", out, "--quiet"], capsys)
        assert code == cli.EXIT_OK, stderr  # a stated, larger tolerance lets it through
    if edit is _no_heldout:
        assert "--no-heldout" in lines[0]


def test_search_file_sets_the_space_and_a_bad_one_is_refused(tmp_path, fast_config, capsys):
    listing = write_listing(tmp_path / "data")
    search = tmp_path / "search.yaml"
    search.write_text("parameters:\n  obs: {low: 100, high: 5000}\n  min_margin: {low: 0.02, high: 0.1, scale: linear}\n"
                      "hold: {demo: 0.5}\npopsize: 3\ngenerations: 2\nwiden: 0\n")
    out = tmp_path / "out"
    code, stdout, stderr = run(["tune", *GUIDE, "--avoiding", listing, "--config", fast_config, "--search", search,
                                "--out", out, "--quiet"], capsys)
    assert code == cli.EXIT_OK, stderr
    m = json.loads((out / "metrics.json").read_text())
    assert set(m["search"]["initial"]["parameters"]) == {"obs", "min_margin"}
    assert m["search"]["initial"]["fixed"] == {"smooth": 1.0, "demo": 0.5, "man": 0.0}
    assert 100 <= m["tuned"]["obs"] <= 5000 and 0.02 <= m["tuned"]["min_margin"] <= 0.1 and m["tuned"]["demo"] == 0.5
    search.write_text("parameters:\n  iterations: {low: 1, high: 5}\n")
    code, stdout, stderr = run(["tune", *GUIDE, "--avoiding", listing, "--search", search, "--out", tmp_path / "o2"], capsys)
    assert code == cli.EXIT_INPUT and "cannot search 'iterations'" in stderr and str(search) in stderr
