"""What every ``mrplan`` command shares: the version, ``-v``/``-q``/``--debug`` before or after
the subcommand, help that shows each flag's default, the exit statuses, and an ``--out`` that
is checked before the work starts and never loses a finished plan.
"""

from __future__ import annotations

import argparse
import sys
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import NoReturn

from agents.exits import MEANING, Exit

#: every exit status of every command (``agents.exits``: the one table); the README's "Exit
#: statuses" table says the same
EXIT_STATUSES: tuple[tuple[int, str], ...] = tuple((int(e), MEANING[e]) for e in Exit)


def package_version() -> str:
    try:
        return version("mrplan")
    except PackageNotFoundError:  # a source tree that was never installed
        return "0+unknown"


def exit_epilog() -> str:
    import textwrap

    lines = ["exit statuses:"]
    for code, text in EXIT_STATUSES:
        lines += textwrap.wrap(text, 78, initial_indent=f"  {code:<4} ",
                               subsequent_indent=" " * 7)
    return "\n".join(lines)


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Shows a flag's default after its help (unless there is none, or the help says it)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        if ("default" in text or default is None or default is False
                or default is argparse.SUPPRESS or not action.option_strings
                or isinstance(action, argparse._CountAction)):
            return text
        if isinstance(default, list | tuple):
            default = ",".join(map(str, default))
        return f"{text} (default: {default})"


class Parser(argparse.ArgumentParser):
    """argparse's parser (and its subcommands', which take its class) with one format for a
    bad flag value, the same as the checks after parsing: ``mrplan plan: --agents: ...``."""

    def error(self, message: str) -> NoReturn:
        import re

        m = re.match(r"argument (\S+?): (.*)", message, re.S)
        if m:
            message = f"{m.group(1).split('/')[-1]}: {m.group(2)}"
        self.print_usage(sys.stderr)
        self.exit(2, f"{self.prog}: {message}\n")


def add_common(parser: argparse.ArgumentParser, *, top: bool) -> None:
    """``-v``/``-q``/``--debug``: on the top parser they count from 0; on a subcommand they
    go to their own destinations (argparse would otherwise reset the top parser's counts)."""
    suffix = "" if top else "_sub"
    parser.add_argument("-v", "--verbose", action="count", default=0, dest="verbose" + suffix,
                        help="more log lines (-vv: debug)")
    parser.add_argument("-q", "--quiet", action="count", default=0, dest="quiet" + suffix,
                        help="fewer log lines: warnings only (-qq: errors only)")
    parser.add_argument("--debug", action="store_true", dest="debug" + suffix,
                        help="show tracebacks of internal errors")


def every_subparser(parser: argparse.ArgumentParser) -> list[argparse.ArgumentParser]:
    """The subcommands' parsers, nested ones (``keys init``) included."""
    out: list[argparse.ArgumentParser] = []
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in dict.fromkeys(action.choices.values()):  # aliases once
                out.append(sub)
                out += every_subparser(sub)
    return out


def finish_parser(parser: argparse.ArgumentParser) -> None:
    """Every subcommand gets the common flags and the formatter that shows defaults."""
    parser.formatter_class = HelpFormatter
    for sub in every_subparser(parser):
        sub.formatter_class = HelpFormatter
        add_common(sub, top=False)


def log_level(args: argparse.Namespace) -> int:
    """INFO by default; each -v one step down (to DEBUG), each -q one step up (to ERROR)."""
    verbose = args.verbose + getattr(args, "verbose_sub", 0)
    quiet = args.quiet + getattr(args, "quiet_sub", 0)
    return min(max(20 - 10 * verbose + 10 * quiet, 10), 40)


def debug(args: argparse.Namespace) -> bool:
    return bool(args.debug or getattr(args, "debug_sub", False))


# --------------------------------------------------------------------------- --out


class BadFlag(Exception):
    """A flag's value that cannot work, found before the work starts (exit 2, flag named)."""

    def __init__(self, flag: str, message: str) -> None:
        super().__init__(f"{flag}: {message}")
        self.flag = flag
        self.message = message


def check_out(out: str | None, flag: str = "--out") -> None:
    """Fail now (BadFlag: exit 2) if ``out`` cannot be written, not after the search.

    Tried for real: the missing directories are made and the file opened for appending,
    then whatever the check made is removed again (so a read-only file system, a file in
    the way or a directory of that name are all caught, as root too)."""
    if not out:
        return
    problem = _out_problem(Path(out))
    if problem:
        raise BadFlag(flag, f"cannot write {out}: {problem}")


def _out_problem(path: Path) -> str | None:
    if path.is_dir():
        return "it is a directory"
    made: list[Path] = []
    try:
        for d in reversed([*path.parents]):
            if not d.exists():
                d.mkdir()
                made.append(d)
            elif not d.is_dir():
                return f"{d} is not a directory"
        existed = path.exists()
        with open(path, "a", encoding="utf-8"):
            pass
        if not existed:
            path.unlink()
    except OSError as exc:
        return exc.strerror or str(exc)
    finally:
        for d in reversed(made):
            try:
                d.rmdir()
            except OSError:
                pass
    return None
