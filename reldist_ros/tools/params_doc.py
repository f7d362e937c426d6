"""The parameter tables as Markdown, for docs/parameters.md (one source: reldist_ros/core/params.py).

    params_doc                                # print the tables
    params_doc --write docs/parameters.md     # replace the block between the params markers in a file
    params_doc --check docs/parameters.md     # exit 1 if that block is not what the tables give

``--write`` and ``--check`` without a file take docs/parameters.md (from the working directory,
as ``results`` takes docs/RESULTS.md). The block sits between ``<!-- params:begin -->`` and
``<!-- params:end -->``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from reldist_ros.bench.processes import strip_ros_args
from reldist_ros.core.params import TABLES, Param, ParamTable

BEGIN, END = "<!-- params:begin -->", "<!-- params:end -->"
DEFAULT_FILE = "docs/parameters.md"  # the parameter reference (the README links to it)


def _default(p: Param) -> str:
    d = p.default
    if isinstance(d, bool):
        return str(d).lower()
    if isinstance(d, list):
        return "robot's home" if p.name == "initial_positions" else "`[" + ", ".join(map(str, d)) + "]`"
    if isinstance(d, str):
        return f"`{d}`" if d else '`""`'
    return f"{d:g}"


def table(name: str, params: ParamTable) -> str:
    """One node's parameters as a Markdown table."""
    lines = [
        f"`{name}`:",
        "",
        "| parameter | default | unit | valid | run time | what |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for p in params.values():
        if p.choices:
            valid = ", ".join(f"`{c}`" for c in p.choices)
        elif p.low is not None or p.high is not None:
            valid = p.range_text.removeprefix("in ")
        else:
            valid = ""
        lines.append(
            f"| `{p.name}` | {_default(p)} | {p.unit} | {valid} | {'yes' if p.runtime else 'read-only'} "
            f"| {p.description.replace('|', '/')} |"
        )
    return "\n".join(lines)


def markdown() -> str:
    """Every node's table."""
    return "\n\n".join(table(name, params) for name, params in TABLES.items())


def replace_block(text: str, block: str) -> str:
    """``text`` with the params block replaced (ValueError if it has no markers)."""
    start, end = text.find(BEGIN), text.find(END)
    if start < 0 or end < start:
        raise ValueError(f"no {BEGIN} ... {END} block")
    return text[: start + len(BEGIN)] + "\n" + block + "\n" + text[end:]


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``params_doc``."""
    parser = argparse.ArgumentParser(prog="params_doc", description=__doc__.splitlines()[0])
    group = parser.add_mutually_exclusive_group()
    group.add_argument(
        "--write",
        metavar="FILE",
        nargs="?",
        const=DEFAULT_FILE,
        help=f"replace the params block of FILE (default {DEFAULT_FILE})",
    )
    group.add_argument(
        "--check",
        metavar="FILE",
        nargs="?",
        const=DEFAULT_FILE,
        help=f"exit 1 if FILE's params block is out of date (default {DEFAULT_FILE})",
    )
    args = parser.parse_args(argv if argv is not None else strip_ros_args(sys.argv[1:]))
    block = markdown()
    if args.write or args.check:
        path = Path(args.write or args.check)
        text = path.read_text()
        try:
            new = replace_block(text, block)
        except ValueError as exc:
            print(f"params_doc: {path}: {exc}", file=sys.stderr)
            return 2
        if args.check:
            if new != text:
                print(f"params_doc: {path}: the parameter tables are out of date (params_doc --write)")
                return 1
            return 0
        path.write_text(new)
        return 0
    print(block)
    return 0


if __name__ == "__main__":
    sys.exit(main())
