"""Command line of :mod:`lsdjax.data`.

``python -m lsdjax.data check DIR``
    Exit status 0 when ``DIR`` is a valid dataset (a summary goes to stdout), 2
    when it is not (one line, our error, to stderr; no traceback).

``python -m lsdjax.data import RAW [--map MAP.toml] --out DIR [--overwrite]``
    Turn the rig exports in ``RAW`` into the dataset ``DIR`` as the mapping file
    says (default ``RAW/map.toml``; see ``docs/data_import.md``).  Exit status 0
    with the import report on stdout (it is also written as
    ``DIR/import_report.md``); 2 with one line ``error: ...`` on stderr for a
    broken map, a broken raw file or an output folder it may not use, and then
    nothing is written.
"""

from __future__ import annotations

import argparse
import sys

from ._errors import LsdjaxError, RecordingError
from ._import import REPORT, import_raw
from ._reader import load_dataset
from ._summary import summarize_dataset


def main(argv: list[str] | None = None) -> int:
    """Run the command line with ``argv`` (default ``sys.argv[1:]``); return the exit status."""
    parser = argparse.ArgumentParser(
        prog="python -m lsdjax.data",
        description="Tools for test recordings in the lsd-recordings/1 exchange format.",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    check = sub.add_parser("check", help="check a dataset folder and print a summary")
    check.add_argument("dir", help="dataset folder (holding manifest.toml)")
    imp = sub.add_parser("import", help="turn a rig's CSV exports into a dataset, as a mapping file says",
                         description="Turn a rig's CSV exports into an lsd-recordings/1 dataset "
                                     "(mapping file format: docs/data_import.md).")
    imp.add_argument("raw", help="folder of the raw CSV exports (the map's file names are relative to it)")
    imp.add_argument("--map", default=None, help="mapping file, lsd-import-map/1 (default RAW/map.toml)")
    imp.add_argument("--out", required=True, help="output dataset folder (must not exist, or be empty)")
    imp.add_argument("--overwrite", action="store_true",
                     help="replace an earlier dataset in --out (never measured data by a synthetic one, "
                          "never a folder holding other files)")
    args = parser.parse_args(argv)

    if args.command == "check":
        try:
            ds = load_dataset(args.dir)
        except RecordingError as exc:
            print(f"error: {args.dir}: {exc}", file=sys.stderr)
            return 2
        print(summarize_dataset(ds))
        print(f"\nOK: {args.dir} is a valid lsd-recordings/1 dataset")
        return 0
    if args.command == "import":
        try:
            result = import_raw(args.raw, args.out, args.map, overwrite=args.overwrite)
        except LsdjaxError as exc:  # every refusal of the map, the raw files or the output folder
            print("error: " + " ".join(str(exc).split()), file=sys.stderr)
            return 2
        print(result.report)
        print(f"OK: wrote {result.path} ({len(result.tests)} tests) with {REPORT}; "
              f"check it with: python -m lsdjax.data check {result.path}")
        return 0
    return 2  # pragma: no cover (argparse rejects unknown commands)


if __name__ == "__main__":
    sys.exit(main())
