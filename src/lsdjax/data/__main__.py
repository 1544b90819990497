"""Command line: ``python -m lsdjax.data check DIR``.

Exit status 0 when ``DIR`` is a valid dataset (a summary goes to stdout), 2
when it is not (one line, our error, to stderr; no traceback).
"""

from __future__ import annotations

import argparse
import sys

from ._errors import RecordingError
from ._reader import load_dataset
from ._summary import summarize_dataset


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m lsdjax.data",
        description="Tools for test recordings in the lsd-recordings/1 exchange format.",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    check = sub.add_parser("check", help="check a dataset folder and print a summary")
    check.add_argument("dir", help="dataset folder (holding manifest.toml)")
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
    return 2  # pragma: no cover (argparse rejects unknown commands)


if __name__ == "__main__":
    sys.exit(main())
