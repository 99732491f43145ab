"""`automa lsp`: the `.hier` language server, over stdin and stdout."""

from __future__ import annotations

import argparse
import logging

from automa_dsl.cli import EXIT_FAILED, EXIT_OK, CommandError


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add `automa lsp`."""
    parser = subparsers.add_parser(
        "lsp",
        help="run the .hier language server (LSP over stdio) for editors",
        description="Speak the Language Server Protocol on stdin and stdout: diagnostics, "
        "completion, hover, go to definition, references, rename and formatting of .hier "
        "files. An editor starts it; it ends on the client's `exit`.",
    )
    parser.add_argument(
        "--stdio", action="store_true", help="use stdin and stdout (the default and only way)"
    )
    parser.add_argument(
        "--log-file", metavar="FILE", help="write the server's log to FILE (default: stderr)"
    )
    parser.add_argument(
        "-v", "--verbose", action="store_true", help="log every message, not only problems"
    )
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    """Serve until the client says `exit` or closes stdin."""
    try:
        from automa_dsl.lsp.server import serve
    except ImportError as error:
        if error.name in ("pygls", "lsprotocol") or str(error.name).startswith("pygls."):
            raise CommandError(
                "the language server needs pygls: pip install 'automa[lsp]'"
            ) from None
        raise
    logging.basicConfig(
        filename=args.log_file,
        level=logging.DEBUG if args.verbose else logging.WARNING,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )
    clean = serve()
    return EXIT_OK if clean else EXIT_FAILED
