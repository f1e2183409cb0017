"""``mpm reproduce``: the paper's Tables 1-8, printed beside the paper's values."""

from __future__ import annotations

from .argtypes import add_method_and_seed

__all__ = ["COMMANDS", "add_parser", "run"]

COMMANDS = {"reproduce"}


def add_parser(subparsers) -> None:
    rp = subparsers.add_parser("reproduce", help="reproduce the paper's Tables 1-8")
    rp.add_argument("--out", metavar="DIR", default="mpm-out", help="output folder (default ./mpm-out)")
    add_method_and_seed(rp)


def run(args) -> int:
    from ..paper.reproduction import reproduce
    from ..report.files import check_output_dir
    from ..report.tables import format_table

    check_output_dir(args.out, "--out")

    res = reproduce(args.out, seed=args.seed, method=args.method, progress=lambda s: print(s, flush=True))
    for k, doc in res.tables.items():
        print()
        print(format_table(doc, doc["paper"], title=f"Table {k}: {doc['title']} ({doc['method']})"))
        print(f"verdicts {'match' if doc['matches_paper'] else 'DO NOT match'} the paper's conclusions")
    n_ok = sum(d["matches_paper"] for d in res.tables.values())
    print()
    print(
        f"{n_ok}/8 tables match the paper's conclusions with {next(iter(res.tables.values()))['method']}; "
        f"{res.paper_method_matches}/8 with the paper's subspace method. "
        f"Wrote {res.out_dir}/ in {res.elapsed:.1f} s."
    )
    return 0 if res.all_match else 1
