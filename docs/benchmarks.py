"""Regenerate the measured blocks of ``docs/benchmarks.md``: run each block's command, paste its output.

Each block of the page is written as::

    <!-- output of: nurbs-env bench NAME [options] -->
    ```
    ...what the command printed, starting with the machine, CPU, threads, date and versions...
    ```
    <!-- end of output -->

and this script reruns every such command (or those whose command contains ``--only``'s text) through
``python -m nurbs_env.benchmarks`` in the current environment and writes its output in place::

    PYTHONPATH=$PWD python docs/benchmarks.py                  # every block (several minutes)
    PYTHONPATH=$PWD python docs/benchmarks.py --only kinematics

A benchmark that fails leaves its block as it was and makes the script exit 1.
"""

from __future__ import annotations

import argparse
import re
import shlex
import subprocess
import sys
from pathlib import Path

PAGE = Path(__file__).resolve().with_name("benchmarks.md")
BLOCK = re.compile(r"(<!-- output of: (?P<command>[^\n]*?) -->\n)```\n(?P<output>.*?)```\n(<!-- end of output -->)", re.S)
PREFIX = "nurbs-env bench "


def blocks(text: str) -> list[tuple[str, str]]:
    """(command, output) of every measured block of the page, in order."""
    return [(m.group("command"), m.group("output")) for m in BLOCK.finditer(text)]


def run(command: str) -> str:
    """The output of one ``nurbs-env bench ...`` command, run as ``python -m nurbs_env.benchmarks ...``."""
    if not command.startswith(PREFIX):
        raise ValueError(f"a block's command must start with {PREFIX!r}; got {command!r}")
    argv = [sys.executable, "-m", "nurbs_env.benchmarks", *shlex.split(command[len(PREFIX):])]
    done = subprocess.run(argv, capture_output=True, text=True, check=False)
    if done.returncode != 0:  # a target not met is still a measurement (exit 0); 1 is a benchmark that failed
        raise RuntimeError(f"{command}: exit {done.returncode}\n{done.stderr[-2000:]}")
    return done.stdout if done.stdout.endswith("\n") else done.stdout + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--only", default="", help="rerun only the blocks whose command contains this text")
    args = parser.parse_args(argv)
    text, failed = PAGE.read_text(), False

    def replace(m: re.Match) -> str:
        nonlocal failed
        command = m.group("command")
        if args.only not in command:
            return m.group(0)
        print(f"running: {command}", file=sys.stderr, flush=True)
        try:
            output = run(command)
        except (RuntimeError, ValueError) as exc:
            print(exc, file=sys.stderr)
            failed = True
            return m.group(0)
        return f"{m.group(1)}```\n{output}```\n{m.group(4)}"

    PAGE.write_text(BLOCK.sub(replace, text))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
