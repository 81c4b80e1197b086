"""``mrplan plot PLAN --mission M --out DIR`` and ``mrplan plan ... --pictures DIR``."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

pytest.importorskip("matplotlib")

from mrplan.cli import main  # noqa: E402

TINY = str(Path(__file__).parents[1] / "data" / "tiny.yaml")


@pytest.fixture(scope="module")
def greenhouse_plan(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("plan") / "plan.json"
    assert main(["plan", "greenhouse", "--setup", "4", "--solver", "greedy",
                 "--out", str(out)]) == 0
    return out


def _pngs(d: Path) -> list[str]:
    return sorted(p.name for p in d.glob("*.png"))


def test_plot_draws_a_saved_plan(greenhouse_plan, tmp_path, capsys):
    out = tmp_path / "pics" / "deep"
    rc = main(["plot", str(greenhouse_plan), "--mission", "greenhouse", "--setup", "4",
               "--out", str(out)])
    assert rc == 0
    assert _pngs(out) == ["front.png", "gantt.png", "occupancy.png", "tree.png"]
    printed = capsys.readouterr().out.split()
    assert printed == [str(out / n) for n in ("gantt.png", "front.png", "tree.png",
                                              "occupancy.png")]
    assert all((out / n).stat().st_size > 10_000 for n in _pngs(out))


def test_plan_with_pictures(tmp_path):
    pics = tmp_path / "pics"
    plan = tmp_path / "plan.json"
    rc = main(["plan", TINY, "--solver", "greedy", "--out", str(plan), "--pictures", str(pics)])
    assert rc == 0
    assert json.loads(plan.read_text())["schedules"]
    assert _pngs(pics) == ["front.png", "gantt.png", "occupancy.png", "tree.png"]  # tiny has a ws


@pytest.mark.parametrize("case", ["no plan file", "not json", "not a plan", "bad mission",
                                  "out is a file", "other mission"])
def test_plot_bad_paths_exit_2_naming_them(case, greenhouse_plan, tmp_path, capsys):
    plan, mission, out = str(greenhouse_plan), "greenhouse", str(tmp_path / "pics")
    expect = ""
    if case == "no plan file":
        plan = expect = str(tmp_path / "missing.json")
    elif case == "not json":
        bad = tmp_path / "bad.json"
        bad.write_text("{")
        plan = expect = str(bad)
    elif case == "not a plan":
        bad = tmp_path / "mission.json"
        bad.write_text(json.dumps({"name": "x", "robots": []}))
        plan, expect = str(bad), f"{bad}: schedules: Field required"
    elif case == "bad mission":
        mission = expect = str(tmp_path / "nowhere.yaml")
    elif case == "out is a file":
        f = tmp_path / "file.png"
        f.write_text("x")
        out, expect = str(f), f"--out: {f}: exists and is not a directory"
    else:
        mission, expect = TINY, "is not in the mission"
    rc = main(["plot", plan, "--mission", mission, "--setup", "4", "--out", out])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert expect in err
    assert "Traceback" not in err and "internal error" not in err


def test_plan_pictures_bad_dir_fails_before_the_search(tmp_path, capsys):
    f = tmp_path / "taken"
    f.write_text("x")
    plan = tmp_path / "plan.json"
    rc = main(["plan", TINY, "--solver", "greedy", "--out", str(plan), "--pictures", str(f)])
    assert rc == 2
    assert f"--pictures: {f}: exists and is not a directory" in capsys.readouterr().err
    assert not plan.exists()


def test_plot_finds_the_mission_the_plan_names(tmp_path, capsys):
    """``mrplan plot PLAN``: the mission from ``stats.mission_source`` (as ``mrplan run``
    writes it), the pictures beside the plan; a plan naming no loadable mission: exit 2."""
    plan = tmp_path / "plan.json"
    assert main(["plan", TINY, "--solver", "greedy", "--out", str(plan)]) == 0
    data = json.loads(plan.read_text())
    data["stats"]["mission_source"] = {"mission": str(Path(TINY).resolve())}
    plan.write_text(json.dumps(data))
    assert main(["plot", str(plan)]) == 0
    assert _pngs(tmp_path) == ["front.png", "gantt.png", "occupancy.png", "tree.png"]
    del data["stats"]["mission_source"]
    plan.write_text(json.dumps(data))
    capsys.readouterr()
    assert main(["plot", str(plan), "--out", str(tmp_path / "x")]) == 2
    assert "give --mission" in capsys.readouterr().err
