"""Where a command's results go: ``--format`` of the table, ``--json PATH`` (``-``: standard output).

Standard output carries one thing a program can read when asked to: with ``--json -`` only the
JSON document, with ``--format csv`` or ``--format json`` only that table; every line meant for
a person (conclusions, summaries, notes) then goes to standard error instead.

Files first.  Whatever a command prints is held until :meth:`Output.release`, which a command
calls once its files are written: a closed or full standard output then loses printed text
only, never a result (the ``--json`` file is written at once).  The ``--json`` path is checked
when the ``Output`` is made, before any computing.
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
        self._held: list[tuple[IO[str], str]] = []
        if self.json_path and not json_to_stdout:
            from ..report.files import check_output_file

            check_output_file(self.json_path, "--json")

    def _write(self, stream: IO[str], text: str) -> None:
        self._held.append((stream, text))

    def table(self, text: str) -> None:
        """Print the rendered table (nothing when the JSON on standard output is the table)."""
        if self._table is not None:
            self._write(self._table, text if text.endswith("\n") else text + "\n")

    def say(self, line: str = "") -> None:
        """Print a line for a person."""
        self._write(self.human, line + "\n")

    def release(self) -> None:
        """Print what was held, in order (call it once the command's files are written)."""
        held, self._held = self._held, []
        for stream, text in held:
            stream.write(text)
        for stream in {id(s): s for s, _ in held}.values():
            stream.flush()

    def json(self, doc: dict[str, Any]) -> None:
        """Write ``doc`` where ``--json`` says (standard output for ``-``; nothing without it)."""
        from ..report.files import write_json
        from ..report.tables import json_text

        if self.json_path == "-":
            self._write(self._out, json_text(doc))
        elif self.json_path:
            write_json(self.json_path, doc)
