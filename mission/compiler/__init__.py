"""The parts of :func:`mission.problem.compile_mission`, in the order it runs them.

Each part turns one section of the mission file into arrays and adds the problems it finds
to a shared :class:`~mission.compiler.checks.Checker`, so that one pass lists them all:
:mod:`.places` (locations, capacities, travel distances), :mod:`.robots`, :mod:`.actions`
(estimates, reachability, claims and loads), :mod:`.tree` (task tree, completability),
:mod:`.precedence` (pairs expanded to actions, cycles).
"""
