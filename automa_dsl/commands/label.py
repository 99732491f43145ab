"""``automa label DATASET --hierarchy X.hier -o labels.h5``: per-step targets for a hierarchy."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from automa_dsl.cli import CommandError


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``label`` sub-command."""
    parser = subparsers.add_parser(
        "label",
        help="turn a hierarchy's label expressions into per-step targets",
        description="slot -> class index, detect -> (u, v) pixels of the named object, "
        "field -> the recorded field, action -> the demonstrated action.",
    )
    parser.add_argument("dataset", type=Path, metavar="DATASET")
    parser.add_argument("--hierarchy", type=Path, required=True, help="the .hier file")
    parser.add_argument(
        "--detector",
        choices=("sim", "owlvit"),
        default="sim",
        help="sim: project true positions; owlvit: detect in the frames",
    )
    parser.add_argument("--owlvit-weights", type=Path, help="local OWL-ViT folder (owlvit)")
    parser.add_argument(
        "--corrupt",
        type=float,
        default=0.0,
        metavar="P",
        help="replace or drop this fraction of the labels",
    )
    parser.add_argument("--seed", type=int, default=0, help="seed for --corrupt")
    parser.add_argument("-o", "--output", type=Path, required=True)
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    """Write the labels file."""
    if not 0.0 <= args.corrupt <= 1.0:
        raise CommandError("--corrupt must be a fraction between 0 and 1")
    from automa_dsl.diagnostics import HierError
    from automa_dsl.loader import load
    from automa_robot.bindings import check_bindings
    from automa_robot.dataset import DatasetError
    from automa_robot.labels import LabelError, write_labels

    try:
        hierarchy = load(args.hierarchy)
    except HierError as error:
        first = error.errors[0] if error.errors else error.diagnostics[0]
        raise CommandError(f"{args.hierarchy}: {first.message}; run `automa check` on it") from None
    detector = None
    try:
        problems = [d for d in check_bindings(hierarchy, args.dataset) if d.severity == "error"]
        if problems:
            raise CommandError(
                f"{problems[0].code} {problems[0].message}; run `automa check "
                f"{args.hierarchy} --data {args.dataset}` for all of them"
            )
        if args.detector == "owlvit":
            if args.owlvit_weights is None or not args.owlvit_weights.is_dir():
                raise CommandError(
                    "--detector owlvit needs --owlvit-weights DIR (a local "
                    "OWL-ViT folder with config and weights)"
                )
            from automa_robot.detectors import OwlVitDetector

            try:
                detector = OwlVitDetector(args.owlvit_weights)
            except (OSError, ValueError) as error:
                raise CommandError(
                    f"{args.owlvit_weights}: cannot load OWL-ViT ({str(error).splitlines()[0]})"
                ) from None
        summary = write_labels(
            hierarchy, args.dataset, args.output, args.detector, args.corrupt, args.seed, detector
        )
    except (DatasetError, LabelError) as error:
        raise CommandError(str(error)) from None
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(
            f"wrote {summary['output']}: {summary['demos']} demos, "
            f"{len(summary['modules'])} labelled modules"
        )
    return 0
