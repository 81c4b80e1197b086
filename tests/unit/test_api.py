"""The public API (``import mrplan``): load a mission, solve it with any solver in one call
shape, get a Result with a SolveStatus; same seed, same plan; bad options are ValueErrors
naming the option, and the command line turns them into exit 2 naming the flag."""

from __future__ import annotations

import importlib.metadata
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from validator import check_plan

import mrplan
from mission.plan import export_mission
from mission.problem import Problem, compile_mission
from mission.result import Result

DATA = Path(__file__).resolve().parents[1] / "data"
TINY = DATA / "tiny.yaml"


def test_plan_a_yaml_mission_in_five_lines() -> None:
    import mrplan

    problem = mrplan.load_mission(str(TINY))
    result = mrplan.solve(problem, "greedy")
    plan = result.plan()
    assert result.status is mrplan.SolveStatus.FEASIBLE and plan["schedules"]
    assert check_plan(export_mission(problem), plan) == []


def test_load_mission_takes_a_path_a_str_a_scenario_name_and_a_dict() -> None:
    import yaml

    by_path = mrplan.load_mission(TINY)
    by_str = mrplan.load_mission(str(TINY))
    by_dict = mrplan.load_mission(yaml.safe_load(TINY.read_text()))
    assert isinstance(by_path, Problem)
    assert by_path.action_ids == by_str.action_ids == by_dict.action_ids
    assert by_path.source == str(TINY)
    gh = mrplan.load_mission("greenhouse", setup=2)
    assert gh.source == "greenhouse(setup 2)" and gh.mission.setup == 2
    weights = mrplan.load_mission(TINY, criteria={"makespan": 1, "cost": 0}).criteria
    assert tuple(weights[1:]) == (1.0, 0.0)


def test_load_mission_names_what_is_wrong() -> None:
    with pytest.raises(mrplan.MissionError, match="no such file, and not a scenario"):
        mrplan.load_mission(DATA / "does-not-exist.yaml")
    with pytest.raises(mrplan.MissionError, match="setup"):
        mrplan.load_mission({"name": "x"}, setup=2)
    # compile_mission reads a path too (issue 11: it used to answer "a mission file holds a
    # mapping at its top level"), giving the same problem as load_mission
    assert compile_mission(str(TINY)).action_ids == mrplan.load_mission(TINY).action_ids


def _stop(solver: str) -> Any:
    return mrplan.AnyOf(mrplan.MaxIterations(300), mrplan.MaxRuntime(20))


@pytest.mark.parametrize("solver", ["greedy", "cbm", "cpsat"])
def test_every_solver_through_the_same_call_shape(solver: str) -> None:
    if solver == "cpsat":
        pytest.importorskip("ortools")
    problem = mrplan.load_mission(TINY)
    result = mrplan.solve(problem, solver, stop=_stop(solver), seed=3)
    assert isinstance(result, mrplan.Result) and result.solver == solver
    assert result.status in (mrplan.SolveStatus.FEASIBLE, mrplan.SolveStatus.OPTIMAL)
    assert result.seed == 3
    plan = result.plan()
    assert plan["seed"] == 3
    assert check_plan(export_mission(problem), plan) == []


def _same(solver: str, problem: Problem, **options: Any) -> None:
    def plan_of() -> str:
        stop = {"greedy": None, "cbm": mrplan.MaxIterations(300),
                "cpsat": mrplan.MaxRuntime(20)}[solver]
        plan = mrplan.solve(problem, solver, stop=stop, seed=5, **options).plan()
        for key in ("wall_s", "stage1_s", "build_s", "branches", "conflicts"):
            plan["stats"].pop(key, None)
        return json.dumps(plan, sort_keys=True)

    assert plan_of() == plan_of()


def test_same_seed_same_plan_greedy_and_cbm() -> None:
    problem = mrplan.load_mission("greenhouse", setup=4)
    _same("greedy", problem)
    _same("cbm", problem, agents=2)


def test_same_seed_same_plan_cpsat() -> None:
    pytest.importorskip("ortools")
    _same("cpsat", mrplan.load_mission(TINY), workers=1)


@pytest.mark.parametrize(("kwargs", "option"), [
    ({"solver": "nope"}, "solver"),
    ({"agents": 0}, "agents"),
    ({"agents": 2.5}, "agents"),
    ({"mu": 0}, "mu"),
    ({"k": -1}, "k"),
    ({"seed": -1}, "seed"),
    ({"seed": "1"}, "seed"),
    ({"stop": "10 s"}, "stop"),
    ({"stop": mrplan.MaxRuntime(0)}, "time_limit"),
    ({"stop": mrplan.AnyOf(mrplan.MaxIterations(5), mrplan.MaxRuntime(-0.0))}, "time_limit"),
    ({"solver": "greedy", "agents": 3}, "agents"),
    ({"solver": "cbm", "workers": 2}, "workers"),
    ({"solver": "cpsat", "workers": 0}, "workers"),
    ({"solver": "cpsat", "stop": mrplan.MaxIterations(5)}, "stop"),
    ({"on_progress": 3}, "on_progress"),
])
def test_bad_options_are_value_errors_naming_the_option(kwargs: dict[str, Any],
                                                        option: str) -> None:
    problem = mrplan.load_mission(TINY)
    with pytest.raises(ValueError) as info:
        mrplan.solve(problem, **kwargs)
    assert isinstance(info.value, mrplan.OptionError)
    assert info.value.option == option
    assert str(info.value).startswith(f"{option}: ")


@pytest.mark.parametrize(("flag", "value"), [
    ("--agents", "0"), ("--time-limit", "-1"), ("--time-limit", "0"), ("--iterations", "-2"),
    ("--mu", "0"), ("--k", "0"), ("--seed", "-1"),
])
def test_cli_bad_flag_values_exit_2_naming_the_flag(
    flag: str, value: str, capsys: pytest.CaptureFixture[str]
) -> None:
    from mrplan.cli import main

    assert main(["plan", str(TINY), "--solver", "greedy", flag, value]) == 2
    err = capsys.readouterr().err
    assert f"mrplan plan: {flag}: " in err and "internal error" not in err


def test_status_enum_keeps_its_strings() -> None:
    st = mrplan.SolveStatus
    assert [s.value for s in st] == ["optimal", "feasible", "infeasible", "unknown"]
    assert st.OPTIMAL == "optimal" and f"{st.FEASIBLE}" == "feasible" and str(st.INFEASIBLE) \
        == "infeasible"
    assert json.dumps({"status": st.OPTIMAL}) == '{"status": "optimal"}'
    res = Result(mrplan.load_mission(TINY), "greedy", "infeasible", None)
    assert res.status is st.INFEASIBLE and not res.feasible
    with pytest.raises(ValueError):
        Result(mrplan.load_mission(TINY), "greedy", "fine", None)


def test_the_facade_exports_what_it_lists_and_a_version() -> None:
    assert mrplan.__version__ == importlib.metadata.version("mrplan")
    for name in mrplan.__all__:
        assert getattr(mrplan, name) is not None, name
    assert set(mrplan.SOLVERS) == {"cbm", "greedy", "cpsat"}
    plan = mrplan.solve(mrplan.load_mission(TINY), "greedy").plan()
    assert mrplan.Plan.model_validate(plan).makespan_s == plan["makespan_s"]
    with pytest.raises(AttributeError):
        mrplan.no_such_thing  # noqa: B018
    # dir() shows the API, not the helpers the facade imports
    assert not {"Any", "TYPE_CHECKING", "importlib", "PackageNotFoundError"} & set(dir(mrplan))
    assert set(mrplan.__all__) <= set(dir(mrplan))


def test_import_mrplan_is_light() -> None:
    """The facade imports what it names on first use: the CLI (and every process it starts)
    does not pay for matplotlib or numba before it needs them."""
    code = ("import sys, mrplan, mrplan.cli\n"
            "print(','.join(m for m in ('matplotlib', 'numba', 'mission.plots') "
            "if m in sys.modules))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, check=True)
    assert out.stdout.strip() == ""


def test_the_readme_quick_start_runs(tmp_path: Path) -> None:
    """The README's Python quick start, as written, on the tiny mission."""
    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text(encoding="utf-8")
    quick = readme.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    code = quick.split("```python\n", 1)[1].split("```", 1)[0]
    assert "import mrplan" in code and len(code.strip().splitlines()) <= 6
    (tmp_path / "mission.yaml").write_text(TINY.read_text(encoding="utf-8"), encoding="utf-8")
    out = subprocess.run([sys.executable, "-c", code.replace("MaxRuntime(10)", "MaxRuntime(2)")],
                         cwd=tmp_path, capture_output=True, text=True, timeout=120, check=True)
    status, makespan, cost = out.stdout.split()
    assert status in ("feasible", "optimal") and float(makespan) > 0 and float(cost) > 0


def test_the_readme_python_api_goes_through_mrplan_alone(tmp_path: Path) -> None:
    """The README's Python API section imports nothing but ``mrplan``, and runs."""
    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text(encoding="utf-8")
    section = readme.split("## Python API", 1)[1].split("\n## ", 1)[0]
    code = section.split("```python\n", 1)[1].split("```", 1)[0]
    imports = [ln for ln in code.splitlines() if ln.startswith(("import ", "from "))]
    assert imports == ["import mrplan"], imports
    run = "import matplotlib\nmatplotlib.use('Agg')\n" + code.replace("MaxRuntime(10)",
                                                                      "MaxRuntime(1)")
    out = subprocess.run([sys.executable, "-c", run], cwd=tmp_path, capture_output=True,
                         text=True, timeout=120, check=True)
    status, makespan, _ = out.stdout.split()
    assert status in ("feasible", "optimal") and float(makespan) > 0
