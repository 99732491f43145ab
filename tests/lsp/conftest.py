"""A language server shared by the tests of a module, started as `automa lsp --stdio`."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from .client import Client

CAPABILITIES = {
    "textDocument": {
        "rename": {"prepareSupport": True},
        "completion": {"completionItem": {"snippetSupport": False}},
    }
}


@pytest.fixture(scope="module")
def server() -> Iterator[Client]:
    client = Client()
    try:
        client.initialize(CAPABILITIES)
        yield client
        assert client.process.poll() is None, f"the server died: {client.stderr()}"
        # A handler that fails answers nothing and logs why: none may have.
        assert "Traceback" not in client.stderr(), client.stderr()
        assert client.shutdown() == 0
    finally:
        client.kill()
