"""rclpy.init for a node's main(), with one line instead of a traceback when the command
line cannot be used: a `--params-file` that is missing or is not valid YAML, or another
argument rcl refuses. The line names the node, the file and rcl's reason; exit status 2."""

from __future__ import annotations

import re
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

import rclpy
import yaml

T = TypeVar("T")
_PARAMS_FILE = re.compile(r"Couldn't parse params file: '--params-file (?P<file>[^']*)'\. "
                          r"Error: (?P<why>[^,]*)")


def init_or_exit(name: str, args: list[str] | None, **options) -> None:
    """rclpy.init(args, **options), or a one-line error and exit status 2. Params files are
    read first, so that rcl's own log lines do not come before the one line."""
    for path in params_files(sys.argv if args is None else args):
        problem = params_file_problem(path)
        if problem:
            print(f"{name}: cannot use the parameters file {path}: {problem}",
                  file=sys.stderr, flush=True)
            sys.exit(2)
    try:
        rclpy.init(args=args, **options)
    except RuntimeError as exc:  # rclpy's RCLError
        print(f"{name}: {command_line_problem(str(exc))}", file=sys.stderr, flush=True)
        sys.exit(2)


def build_or_exit(name: str, factory: Callable[[], T]) -> T:
    """factory(): the node, or, for a configuration it refuses (ValueError or OSError: a bad
    parameter, a missing model file, an unwritable bag directory), one `<name>: <reason>`
    line, rclpy shut down and exit status 2."""
    try:
        return factory()
    except (ValueError, OSError) as exc:
        print(f"{name}: {exc}", file=sys.stderr, flush=True)
        rclpy.try_shutdown()
        sys.exit(2)


def command_line_problem(message: str) -> str:
    """rcl's message for an unusable command line, as one readable clause."""
    found = _PARAMS_FILE.search(message)
    if found:
        return f"cannot use the parameters file {found['file']}: {found['why'].strip()}"
    return message.splitlines()[0] if message else "rcl refused the command line"


def params_files(argv: list[str]) -> list[str]:
    """The files named by `--params-file` after `--ros-args`."""
    if "--ros-args" not in argv:
        return []
    ros = argv[argv.index("--ros-args") + 1:]
    return [ros[i + 1] for i, arg in enumerate(ros[:-1]) if arg == "--params-file"]


def params_file_problem(path: str) -> str | None:
    """Why `path` cannot be a params file (missing, unreadable, not YAML, no mapping)."""
    try:
        text = Path(path).read_text()
    except OSError as exc:
        return exc.strerror or str(exc)
    try:
        content = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" (line {mark.line + 1})" if mark is not None else ""
        return f"not valid YAML{where}: {getattr(exc, 'problem', None) or exc}"
    if not isinstance(content, dict):
        return "not a mapping of node names to ros__parameters"
    return None
