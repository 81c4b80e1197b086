"""The team's gossip budget (agents/robot/phase.py): what one robot sends falls as 1/n with
the team, so that what each receives does not grow with it; archives at "stop" too."""

from __future__ import annotations

import pytest

from agents.robot.phase import (
    FINAL_MIN,
    FINAL_PLANS,
    PROGRESS_HZ,
    TEAM_ELITE_BYTES_PER_S,
    TEAM_ELITES_PER_S,
    TEAM_PROGRESS_PER_S,
    elites_interval,
    final_plans,
    progress_interval,
)


@pytest.mark.parametrize("team", [1, 3, 4, 16, 32, 64])
@pytest.mark.parametrize("size", [500, 12_000, 120_000])
def test_what_a_robot_receives_stays_within_the_team_budget(team: int, size: int) -> None:
    every = elites_interval(team, size)
    # the other robots, each at its fastest: messages and bytes a robot takes in per second
    rate_in = (team - 1) / every
    assert rate_in <= TEAM_ELITES_PER_S + 1e-9
    assert rate_in * size <= TEAM_ELITE_BYTES_PER_S + 1e-6
    assert elites_interval(2 * team, size) == pytest.approx(2 * every)  # 1/n per robot


def test_small_teams_keep_their_pace_and_archives_are_bounded_in_total() -> None:
    assert elites_interval(3, 1000) <= 0.4  # greenhouse setup 4: well under a second
    assert final_plans(3) >= 50  # a small team's archives (50 plans) go whole
    for team in (16, 32, 64, 200):
        assert final_plans(team) * team <= max(FINAL_PLANS, FINAL_MIN * team)
    assert final_plans(1000) == FINAL_MIN


@pytest.mark.parametrize("team", [1, 3, 8, 16, 32, 64])
def test_progress_the_broker_takes_in_stays_within_the_team_budget(team: int) -> None:
    """Small teams keep 2 Hz; a large one shares the team's budget (32 robots: every 2 s)."""
    every = progress_interval(team)
    assert every >= 1.0 / PROGRESS_HZ
    assert team / every <= max(TEAM_PROGRESS_PER_S, team * PROGRESS_HZ) + 1e-9
    assert team / every <= TEAM_PROGRESS_PER_S + 1e-9 or every == 1.0 / PROGRESS_HZ
    if team <= TEAM_PROGRESS_PER_S / PROGRESS_HZ:
        assert every == 1.0 / PROGRESS_HZ
    assert progress_interval(32) == pytest.approx(2.0)
