"""``mission.check.completes_tree`` (its own pass since issue 27) says exactly what
``tree_problems`` says: complete when it finds no problem, on every kind of choice."""

from __future__ import annotations

import numpy as np
import pytest

from mission.check import completes_tree, tree_problems
from mission.decompose import decompose
from mission.problem import compile_mission
from scenarios.greenhouse import build_greenhouse


@pytest.mark.parametrize("setup", [1, 3, 4, 5])
def test_completes_tree_is_tree_problems_finding_none(setup: int) -> None:
    p = compile_mission(build_greenhouse(setup))
    rng = np.random.default_rng(setup)
    choices: list[list[int]] = [[], list(range(p.n_actions))]
    for alt in decompose(p).alternatives:  # complete choices, then each one action short
        acts = sorted(alt.actions)
        choices.append(acts)
        choices += [acts[:i] + acts[i + 1:] for i in rng.choice(len(acts), 5)]
        extra = [a for a in range(p.n_actions) if a not in set(acts)]
        if extra:
            choices.append(acts + [int(rng.choice(extra))])
    for _ in range(40):  # random subsets of every size
        k = int(rng.integers(0, p.n_actions + 1))
        choices.append([int(a) for a in rng.choice(p.n_actions, k, replace=False)])
    seen = set()
    for acts in choices:
        want = not tree_problems(p, set(acts))
        seen.add(want)
        assert completes_tree(p, acts) == want, acts
    assert seen == {True, False}
