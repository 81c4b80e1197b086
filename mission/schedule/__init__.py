"""The schedule builder: from ordered actions per robot to the semi-active schedule.

This is the hottest code in mrplan (every operator evaluates candidates with it), so the
loop is compiled with numba and works on flat arrays with preallocated scratch buffers.
A genotype is a list of routes, one sequence of action indices per robot; it is flattened
to ``route_ptr`` / ``route_act`` (CSR) for the kernel.

Each action starts at the earliest time at which its robot is free and has travelled to
it, and every chosen predecessor (on any robot) has finished. Actions are processed in a
topological order of the graph made of route order plus precedence; if some action never
becomes ready the order deadlocks, which is reported (status DEADLOCK), never looped on.

The package: ``status`` (status codes), ``kernels`` (the schedule kernels), ``moves``
(insertion and route-move kernels), ``arrays`` (named views of the kernels' tuples) and
``evaluator`` (`Evaluator`, `Schedule`), ``incremental`` (a move scored from what it
touches: `IncrementalEvaluator`; its kernels in ``incremental_kernels``). Every name is
re-exported here.
"""

from .arrays import InsertScratch, ProblemArrays, RouteLists, Routes, Scratch
from .evaluator import Evaluator, Interrupted, Schedule, ScheduleEntry, reference_scales
from .incremental import FULL, INCREMENTAL, SKIPPED, IncrementalEvaluator, incremental_kernel
from .kernels import _earliest as _earliest
from .kernels import _hpop as _hpop
from .kernels import _hpush as _hpush
from .kernels import _schedule as _schedule
from .kernels import _schedule_plain as _schedule_plain
from .kernels import _travel as _travel
from .kernels import schedule_kernel
from .moves import MOVE, REVERSE, SWAP, insertion_kernel, route_move_kernel
from .moves import _ancestors as _ancestors
from .status import (
    DEADLOCK,
    DUPLICATE,
    INCAPABLE,
    OK,
    OVERLOAD,
    OVERTIME,
    RESOURCE_DEADLOCK,
    STATUS_TEXT,
    UNREACHABLE,
)

__all__ = [
    "DEADLOCK", "DUPLICATE", "FULL", "INCAPABLE", "INCREMENTAL", "IncrementalEvaluator", "MOVE", "OK", "OVERLOAD", "OVERTIME",
    "RESOURCE_DEADLOCK",
    "REVERSE", "SKIPPED", "STATUS_TEXT", "SWAP", "UNREACHABLE", "Evaluator", "InsertScratch",
    "Interrupted",
    "ProblemArrays", "RouteLists", "Routes", "Schedule", "ScheduleEntry", "Scratch",
    "incremental_kernel", "insertion_kernel", "reference_scales", "route_move_kernel", "schedule_kernel",
]
