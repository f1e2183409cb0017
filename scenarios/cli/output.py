"""Where a command's results go: ``--format`` of the table, ``--json PATH`` (``-``: standard output).

Standard output carries one thing a program can read when asked to: with ``--json -`` only the
JSON document, with ``--format csv`` or ``--format json`` only that table; every line meant for
a person (conclusions, summaries, notes) then goes to standard error instead.
"""

from __future__ import annotations

import sys
from typing import IO, Any

__all__ = ["Output", "add_output_arguments"]

# the choices of --format (the same as report.tables.FORMATS, kept here so the CLI loads no numpy)
FORMAT_CHOICES = ("text", "long", "markdown", "csv", "json")


def add_output_arguments(sp, what: str = "the results") -> None:
    """``--format`` and ``--json`` of the commands that print a results table."""
    sp.add_argument(
        "--format",
        choices=FORMAT_CHOICES,
        default="text",
        help="how to print the table: text (a column per channel up to 4 channels, else a row per "
        "channel), long (a row per channel), markdown, csv or json (default text)",
    )
    sp.add_argument(
        "--json", metavar="PATH", help=f"write {what} as JSON; '-' writes it to standard output alone"
    )


class Output:
    """The streams of one command run, from its ``--format`` and ``--json`` arguments."""

    def __init__(self, args, stdout: IO[str] | None = None, stderr: IO[str] | None = None) -> None:
        self.format: str = args.format
        self.json_path: str | None = args.json
        out = sys.stdout if stdout is None else stdout
        err = sys.stderr if stderr is None else stderr
        self._out = out
        json_to_stdout = self.json_path == "-"
        machine = json_to_stdout or self.format in ("csv", "json")
        #: the stream for lines a person reads
        self.human: IO[str] = err if machine else out
        self._table: IO[str] | None = err if json_to_stdout else out
        if json_to_stdout and self.format == "json":
            self._table = None  # the same JSON once, on standard output

    def table(self, text: str) -> None:
        """Print the rendered table (nothing when the JSON on standard output is the table)."""
        if self._table is not None:
            self._table.write(text if text.endswith("\n") else text + "\n")
            self._table.flush()

    def say(self, line: str = "") -> None:
        """Print a line for a person."""
        print(line, file=self.human, flush=True)

    def json(self, doc: dict[str, Any]) -> None:
        """Write ``doc`` where ``--json`` says (standard output for ``-``; nothing without it)."""
        from ..report.files import write_json
        from ..report.tables import json_text

        if self.json_path == "-":
            self._out.write(json_text(doc))
            self._out.flush()
        elif self.json_path:
            write_json(self.json_path, doc)
