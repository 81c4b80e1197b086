"""Standard instance files of any name (issue 11): ``jobshop:PATH`` (OR-Library or Taillard),
``fjsp:PATH`` (.fjs) and ``cmdvrp:PATH`` (Cordeau), from small files the tests write."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from agents.search.greedy import solve_greedy
from mission.errors import MissionError
from mission.problem import compile_mission
from scenarios import resolve

#: 3 jobs x 2 machines; job j's operations as (machine from 0, duration)
JOBS = [[(0, 3), (1, 2)], [(1, 4), (0, 1)], [(1, 2), (0, 3)]]

TAILLARD = """Nb of jobs, Nb of Machines, Time seed, Machine seed, Upper bound, Lower bound
           3           2   840612802   398197754           8           8
Times
 3 2
 4 1
 2 3
Machines
 1 2
 2 1
 2 1
"""

TAILLARD_COMPACT = "3 2\n3 2\n4 1\n2 3\n1 2\n2 1\n2 1\n"

ORLIB_SEVERAL = """ +++++++++++++++++++++++++++++

 instance one

 +++++++++++++++++++++++++++++
 a first instance, 1x1
 1 1
 0 9
 +++++++++++++++++++++++++++++

 instance two

 +++++++++++++++++++++++++++++
 the one we want, 3x2
 3 2
 0 3 1 2
 1 4 0 1
 1 2 0 3
 +++++++++++++++++++++++++++++
"""

#: FJSPLIB layout: machines from 1, an average as a float, tabs
FJS = "2\t2\t1.5\n2  2 1 3 2 5  1 2 4\n2  1 1 2  2 1 6 2 1\n"

#: Cordeau type 2: 2 vehicles per depot, 3 customers, 2 depots
CORDEAU = """2 2 3 2
0 10
0 10
1 1 1 1 4 1 1 3
2 9 1 2 5 1 1 2
3 5 5 1 1 1 1 3
4 0 0 0 0 0 0
5 10 0 0 0 0 0
"""


def write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def operations(m: dict[str, Any]) -> list[list[tuple[int, float]]]:
    """The mission's jobs as (machine, duration) per operation, in precedence order."""
    jobs: list[list[tuple[int, float]]] = []
    for job in m["tree"]["children"]:
        ops = []
        for leaf in job["children"]:
            by = next(a for a in m["actions"] if a["id"] == leaf["action"])["by"]
            ((machine, est),) = by.items()
            ops.append((int(machine[1:]), est["duration_s"]))
        jobs.append(ops)
    return jobs


def plans(m: dict[str, Any], source: str) -> float:
    result = solve_greedy(compile_mission(m, source))
    assert result.feasible
    return float(result.plan()["makespan_s"])


@pytest.mark.parametrize("text", [TAILLARD, TAILLARD_COMPACT], ids=["taillard", "compact"])
def test_taillard_file_of_any_name(tmp_path: Path, text: str) -> None:
    path = write(tmp_path, "my-shop.dat", text)
    m, source = resolve(f"jobshop:{path}")
    assert source == f"jobshop:{path}"
    assert operations(m) == JOBS  # Taillard numbers machines from 1
    assert [r["id"] for r in m["robots"]] == ["m0", "m1"]
    assert plans(m, source) >= 7


def test_orlibrary_file_of_several_instances_by_name(tmp_path: Path) -> None:
    path = write(tmp_path, "jobshop1.txt", ORLIB_SEVERAL)
    m, _ = resolve(f"jobshop:{path}#two")
    assert operations(m) == JOBS
    assert m["name"] == "jobshop-two"
    first, _ = resolve(f"jobshop:{path}")  # no name: the first instance
    assert operations(first) == [[(0, 9)]]
    with pytest.raises(MissionError, match="no `instance three` line"):
        resolve(f"jobshop:{path}#three")


def test_taillard_file_with_a_missing_row_names_the_file(tmp_path: Path) -> None:
    path = write(tmp_path, "short.txt", TAILLARD_COMPACT.rsplit("2 1", 1)[0])
    with pytest.raises(MissionError) as info:
        resolve(f"jobshop:{path}")
    assert "short" in str(info.value) and "6 rows expected" in str(info.value)


def test_fjs_file_of_any_name(tmp_path: Path) -> None:
    path = write(tmp_path, "Shop 1.fjs", FJS)
    m, source = resolve(f"fjsp:{path}")
    by = {a["id"]: {r: e["duration_s"] for r, e in a["by"].items()} for a in m["actions"]}
    assert by == {"j0.o0": {"m0": 3, "m1": 5}, "j0.o1": {"m1": 4},
                  "j1.o0": {"m0": 2}, "j1.o1": {"m0": 6, "m1": 1}}
    assert plans(m, source) >= 4


def test_cordeau_file_of_any_name(tmp_path: Path) -> None:
    path = write(tmp_path, "depots-3.txt", CORDEAU)
    m, source = resolve(f"cmdvrp:{path}:closed")
    assert [r["id"] for r in m["robots"]] == ["d1-v1", "d1-v2", "d2-v1", "d2-v2"]
    assert all(r["end"] == r["start"] for r in m["robots"])
    acts = {a["id"]: a for a in m["actions"]}
    assert acts["c2"]["by"].keys() == {"d2-v1", "d2-v2"}  # mask 2: the second depot only
    assert acts["c2"]["meta"] == {"demand": 5}
    plans(m, source)
    capped, _ = resolve(f"cmdvrp:{path}:closed:cap")
    assert all(r["payload"] == 10 for r in capped["robots"])


def test_missing_instance_file_is_a_mission_error(tmp_path: Path) -> None:
    for kind in ("jobshop", "fjsp", "cmdvrp"):
        with pytest.raises(MissionError, match="no such file"):
            resolve(f"{kind}:{tmp_path / 'nope.txt'}")
