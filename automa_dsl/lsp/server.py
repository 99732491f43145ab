"""The LSP server (pygls): each request is answered from one analysis per document version.

Documents are kept here, not in pygls's workspace: changes are applied with the positions of
`automa_dsl.lsp.positions`, which follow LSP's line breaks and the negotiated encoding. Every
handler catches what it does not expect, logs it, and answers with nothing, so that no text,
however broken, takes the server down.
"""

from __future__ import annotations

import functools
import gc
import logging
import re
from collections.abc import Callable, Generator
from functools import cached_property
from pathlib import Path
from typing import Any, ParamSpec, TypeVar

from lsprotocol import types
from pygls.capabilities import ServerCapabilitiesBuilder
from pygls.exceptions import JsonRpcException, JsonRpcInvalidParams
from pygls.lsp.server import LanguageServer
from pygls.protocol import LanguageServerProtocol, lsp_method
from pygls.uris import from_fs_path, to_fs_path

from automa_dsl import diagnostics as hier_diagnostics
from automa_dsl.checker import analyse
from automa_dsl.diagnostics import HierError, Span
from automa_dsl.formatter import format_text
from automa_dsl.loader import Analysis, analyse_text, decode_source, read_source
from automa_dsl.lsp import completion, hover
from automa_dsl.lsp.positions import UTF8, UTF16, UTF32, LineIndex, apply_edit
from automa_dsl.lsp.symbols import (
    Occurrence,
    RenameError,
    SymbolIndex,
    build_index,
    check_new_name,
    rename_edits,
)

logger = logging.getLogger("automa.lsp")

SOURCE = "automa"
TRIGGER_CHARACTERS = ["-", ",", ":", "~", "(", "@"]
_DID_YOU_MEAN = re.compile(r"did you mean `([^`]+)`\?")

_KINDS = {
    "keyword": types.CompletionItemKind.Keyword,
    "input": types.CompletionItemKind.Variable,
    "module": types.CompletionItemKind.Module,
    "type": types.CompletionItemKind.TypeParameter,
    "label": types.CompletionItemKind.Function,
    "mode": types.CompletionItemKind.EnumMember,
    "slot": types.CompletionItemKind.Constant,
    "hierarchy": types.CompletionItemKind.File,
    "argument": types.CompletionItemKind.Property,
}
_ENCODINGS = {
    types.PositionEncodingKind.Utf8: UTF8,
    types.PositionEncodingKind.Utf16: UTF16,
    types.PositionEncodingKind.Utf32: UTF32,
}


class OpenDocument:
    """One version of an open document and everything computed from it, once."""

    def __init__(self, uri: str, text: str, version: int | None, encoding: str) -> None:
        self.uri = uri
        self.text = text
        self.version = version
        self.encoding = encoding
        self.path = _path_of(uri)

    def changed(self, text: str, version: int | None) -> OpenDocument:
        """The next version."""
        return OpenDocument(self.uri, text, version, self.encoding)

    @cached_property
    def lines(self) -> LineIndex:
        return LineIndex(self.text, self.encoding)

    @cached_property
    def analysis(self) -> Analysis:
        return analyse_text(self.text, str(self.path) if self.path else self.uri)

    @cached_property
    def symbols(self) -> SymbolIndex | None:
        document = self.analysis.document
        return build_index(document, self.lines) if document is not None else None

    @cached_property
    def layers(self) -> dict[str, int] | dict[str, int | None]:
        analysis = self.analysis
        if analysis.ok and analysis.hierarchy is not None:
            try:
                return analyse(analysis.hierarchy, analysis.source_map).layers
            except HierError:
                pass
        return hover.tree_layers(self.symbols) if self.symbols is not None else {}

    def range(self, start: int, end: int) -> types.Range:
        (line, character), (end_line, end_character) = (
            self.lines.position(start),
            self.lines.position(end),
        )
        return types.Range(types.Position(line, character), types.Position(end_line, end_character))

    def span_range(self, span: Span | None) -> types.Range:
        if span is None:
            return types.Range(types.Position(0, 0), types.Position(0, 0))
        return self.range(*self.lines.span_offsets(span))

    def offset(self, position: types.Position) -> int:
        return self.lines.offset(position.line, position.character)


def _path_of(uri: str) -> Path | None:
    try:
        path = to_fs_path(uri) if uri.startswith("file:") else None
    except Exception:  # a malformed URI is only a document without a folder
        return None
    return Path(path) if path else None


class HierProtocol(LanguageServerProtocol):
    """pygls's protocol, with the documents kept by the server instead of pygls's workspace."""

    @lsp_method(types.TEXT_DOCUMENT_DID_OPEN)
    def lsp_text_document__did_open(
        self, params: types.DidOpenTextDocumentParams
    ) -> Generator[Any, Any, None]:
        if (handler := self.fm.features.get(types.TEXT_DOCUMENT_DID_OPEN)) is not None:
            yield handler, (params,), None

    @lsp_method(types.TEXT_DOCUMENT_DID_CHANGE)
    def lsp_text_document__did_change(
        self, params: types.DidChangeTextDocumentParams
    ) -> Generator[Any, Any, None]:
        if (handler := self.fm.features.get(types.TEXT_DOCUMENT_DID_CHANGE)) is not None:
            yield handler, (params,), None

    @lsp_method(types.TEXT_DOCUMENT_DID_CLOSE)
    def lsp_text_document__did_close(
        self, params: types.DidCloseTextDocumentParams
    ) -> Generator[Any, Any, None]:
        if (handler := self.fm.features.get(types.TEXT_DOCUMENT_DID_CLOSE)) is not None:
            yield handler, (params,), None


class HierServer(LanguageServer):
    """The `.hier` language server and its open documents."""

    def __init__(self) -> None:
        super().__init__(
            "automa-lsp",
            _version(),
            protocol_cls=HierProtocol,
            text_document_sync_kind=types.TextDocumentSyncKind.Incremental,
        )
        self.documents: dict[str, OpenDocument] = {}
        self.encoding = UTF16
        self.snippets = False
        self.shut_down = False

    def document(self, uri: str) -> OpenDocument | None:
        return self.documents.get(uri)

    def publish(self, document: OpenDocument) -> None:
        self.text_document_publish_diagnostics(
            types.PublishDiagnosticsParams(
                uri=document.uri,
                diagnostics=[lsp_diagnostic(document, d) for d in document.analysis.diagnostics],
                version=document.version,
            )
        )


def _version() -> str:
    try:
        from importlib.metadata import version

        return version("automa")
    except Exception:
        return "0"


def lsp_diagnostic(document: OpenDocument, found: hier_diagnostics.Diagnostic) -> types.Diagnostic:
    """One of our diagnostics as LSP's: the same code, place, message and hint."""
    message = found.message if found.hint is None else f"{found.message}\nhint: {found.hint}"
    severity = (
        types.DiagnosticSeverity.Warning
        if found.severity == "warning"
        else types.DiagnosticSeverity.Error
    )
    return types.Diagnostic(
        range=document.span_range(found.span),
        message=message,
        severity=severity,
        code=found.code,
        source=SOURCE,
        data={"hint": found.hint} if found.hint else None,
    )


P = ParamSpec("P")
R = TypeVar("R")


def guarded(handler: Callable[P, R]) -> Callable[P, R | None]:
    """Answer nothing (and log the error) when a handler fails on something unforeseen."""

    @functools.wraps(handler)
    def run(*args: P.args, **kwargs: P.kwargs) -> R | None:
        try:
            return handler(*args, **kwargs)
        except JsonRpcException:
            raise
        except Exception:
            logger.exception("%s failed", handler.__name__)
            return None

    return run


def create_server() -> HierServer:
    """A server with every feature registered."""
    server = HierServer()

    @server.feature(types.INITIALIZE)
    @guarded
    def initialize(ls: HierServer, params: types.InitializeParams) -> None:
        chosen = ServerCapabilitiesBuilder.choose_position_encoding(params.capabilities)
        ls.encoding = _ENCODINGS.get(chosen, UTF16)  # type: ignore[call-overload]
        text_capabilities = params.capabilities.text_document
        item = (
            text_capabilities.completion.completion_item
            if text_capabilities is not None and text_capabilities.completion is not None
            else None
        )
        ls.snippets = bool(item is not None and item.snippet_support)

    @server.feature(types.SHUTDOWN)
    def shutdown(ls: HierServer, *args: Any) -> None:
        ls.shut_down = True

    @server.feature(types.TEXT_DOCUMENT_DID_OPEN)
    @guarded
    def did_open(ls: HierServer, params: types.DidOpenTextDocumentParams) -> None:
        item = params.text_document
        document = OpenDocument(item.uri, item.text, item.version, ls.encoding)
        ls.documents[item.uri] = document
        ls.publish(document)

    @server.feature(types.TEXT_DOCUMENT_DID_CHANGE)
    @guarded
    def did_change(ls: HierServer, params: types.DidChangeTextDocumentParams) -> None:
        uri = params.text_document.uri
        document = ls.documents.get(uri) or OpenDocument(uri, "", None, ls.encoding)
        text = document.text
        for change in params.content_changes:
            if isinstance(change, types.TextDocumentContentChangePartial):
                lines = LineIndex(text, ls.encoding)
                start = lines.offset(change.range.start.line, change.range.start.character)
                end = lines.offset(change.range.end.line, change.range.end.character)
                text = apply_edit(text, start, end, change.text)
            else:
                text = change.text
        document = document.changed(text, params.text_document.version)
        ls.documents[uri] = document
        ls.publish(document)

    @server.feature(types.TEXT_DOCUMENT_DID_CLOSE)
    @guarded
    def did_close(ls: HierServer, params: types.DidCloseTextDocumentParams) -> None:
        uri = params.text_document.uri
        ls.documents.pop(uri, None)
        ls.text_document_publish_diagnostics(
            types.PublishDiagnosticsParams(uri=uri, diagnostics=[])
        )

    @server.feature(
        types.TEXT_DOCUMENT_COMPLETION,
        types.CompletionOptions(trigger_characters=TRIGGER_CHARACTERS),
    )
    @guarded
    def complete(ls: HierServer, params: types.CompletionParams) -> types.CompletionList | None:
        document = ls.document(params.text_document.uri)
        if document is None:
            return None
        offset = document.offset(params.position)
        folder = document.path.parent if document.path is not None else None
        stem = document.path.stem if document.path is not None else None
        found = completion.complete(document.text, offset, folder, stem)
        items = [
            types.CompletionItem(
                label=candidate.label,
                kind=_KINDS[candidate.kind],
                detail=candidate.detail,
                sort_text=f"{candidate.sort:04d}",
                insert_text=candidate.snippet if ls.snippets and candidate.snippet else None,
                insert_text_format=(
                    types.InsertTextFormat.Snippet if ls.snippets and candidate.snippet else None
                ),
            )
            for candidate in found
        ]
        return types.CompletionList(is_incomplete=False, items=items)

    @server.feature(types.TEXT_DOCUMENT_HOVER)
    @guarded
    def on_hover(ls: HierServer, params: types.HoverParams) -> types.Hover | None:
        document = ls.document(params.text_document.uri)
        if document is None:
            return None
        offset = document.offset(params.position)
        index = document.symbols
        occurrence = index.at(offset) if index is not None else None
        if index is not None and occurrence is not None:
            definition = index.definitions.get(occurrence.name)
            if definition is not None:
                text = hover.describe(
                    definition,
                    index,
                    document.lines,
                    document.analysis.hierarchy,
                    document.layers,
                )
                return _hover(document, text, occurrence.start, occurrence.end)
        word = hover.describe_word(document.text, offset)
        if word is None:
            return None
        text, (start, end) = word
        return _hover(document, text, start, end)

    @server.feature(types.TEXT_DOCUMENT_DEFINITION)
    @guarded
    def definition(ls: HierServer, params: types.DefinitionParams) -> types.Location | None:
        document = ls.document(params.text_document.uri)
        if document is None:
            return None
        offset = document.offset(params.position)
        found = _symbol_at(document, offset)
        if found is not None:
            index, occurrence = found
            target = index.definitions.get(occurrence.name)
            if target is not None:
                definition_at = target.occurrence
                return types.Location(
                    document.uri, document.range(definition_at.start, definition_at.end)
                )
        return _in_parent(ls, document, offset)

    @server.feature(types.TEXT_DOCUMENT_REFERENCES)
    @guarded
    def references(ls: HierServer, params: types.ReferenceParams) -> list[types.Location] | None:
        document = ls.document(params.text_document.uri)
        if document is None:
            return None
        found = _symbol_at(document, document.offset(params.position))
        if found is None:
            return None
        index, occurrence = found
        if occurrence.name not in index.definitions:
            return None
        places = index.references(occurrence.name, params.context.include_declaration)
        return [types.Location(document.uri, document.range(o.start, o.end)) for o in places]

    @server.feature(types.TEXT_DOCUMENT_PREPARE_RENAME)
    @guarded
    def prepare_rename(
        ls: HierServer, params: types.PrepareRenameParams
    ) -> types.PrepareRenamePlaceholder | None:
        document = ls.document(params.text_document.uri)
        if document is None:
            return None
        found = _symbol_at(document, document.offset(params.position))
        if found is None or found[1].name not in found[0].definitions:
            return None
        occurrence = found[1]
        return types.PrepareRenamePlaceholder(
            range=document.range(occurrence.start, occurrence.end), placeholder=occurrence.name
        )

    @server.feature(types.TEXT_DOCUMENT_RENAME, types.RenameOptions(prepare_provider=True))
    @guarded
    def rename(ls: HierServer, params: types.RenameParams) -> types.WorkspaceEdit | None:
        document = ls.document(params.text_document.uri)
        if document is None:
            return None
        found = _symbol_at(document, document.offset(params.position))
        if found is None or found[1].name not in found[0].definitions:
            raise JsonRpcInvalidParams("only an input or module name can be renamed here")
        index, occurrence = found
        try:
            edits = rename_edits(index, occurrence.name, params.new_name)
        except RenameError as error:
            raise JsonRpcInvalidParams(str(error)) from None
        changes = [
            types.TextEdit(document.range(edit.start, edit.end), edit.text) for edit in edits
        ]
        return types.WorkspaceEdit(changes={document.uri: changes})

    @server.feature(types.TEXT_DOCUMENT_FORMATTING)
    @guarded
    def formatting(
        ls: HierServer, params: types.DocumentFormattingParams
    ) -> list[types.TextEdit] | None:
        document = ls.document(params.text_document.uri)
        if document is None:
            return None
        try:
            formatted = format_text(document.text, document.uri)
        except HierError:
            return []  # it does not parse: leave it as it is
        if formatted == document.text:
            return []
        return [types.TextEdit(document.range(0, len(document.text)), formatted)]

    @server.feature(types.TEXT_DOCUMENT_DOCUMENT_SYMBOL)
    @guarded
    def symbols(
        ls: HierServer, params: types.DocumentSymbolParams
    ) -> list[types.DocumentSymbol] | None:
        document = ls.document(params.text_document.uri)
        if document is None or document.symbols is None:
            return None
        found = []
        for item in document.analysis.document.items if document.analysis.document else ():
            if item.keyword.value not in ("input", "module") or item.name is None:
                continue
            kind = (
                types.SymbolKind.Variable
                if item.keyword.value == "input"
                else types.SymbolKind.Module
            )
            whole = document.span_range(item.span)
            name = document.span_range(item.name.span)
            detail = (
                " ".join(document.text[slice(*document.lines.span_offsets(item.type.span))].split())
                if item.type is not None
                else None
            )
            found.append(types.DocumentSymbol(item.name.value, kind, whole, name, detail=detail))
        return found

    @server.feature(
        types.TEXT_DOCUMENT_CODE_ACTION,
        types.CodeActionOptions(code_action_kinds=[types.CodeActionKind.QuickFix]),
    )
    @guarded
    def code_actions(
        ls: HierServer, params: types.CodeActionParams
    ) -> list[types.CodeAction] | None:
        document = ls.document(params.text_document.uri)
        if document is None:
            return None
        actions = []
        for diagnostic in params.context.diagnostics:
            hint = diagnostic.data.get("hint") if isinstance(diagnostic.data, dict) else None
            match = _DID_YOU_MEAN.fullmatch(hint or "")
            if diagnostic.source != SOURCE or match is None:
                continue
            replacement = match.group(1)
            edit = types.TextEdit(diagnostic.range, replacement)
            actions.append(
                types.CodeAction(
                    title=f"Change to `{replacement}`",
                    kind=types.CodeActionKind.QuickFix,
                    diagnostics=[diagnostic],
                    edit=types.WorkspaceEdit(changes={document.uri: [edit]}),
                    is_preferred=True,
                )
            )
        return actions

    return server


def _hover(document: OpenDocument, text: str, start: int, end: int) -> types.Hover:
    return types.Hover(
        contents=types.MarkupContent(kind=types.MarkupKind.Markdown, value=text),
        range=document.range(start, end),
    )


def _symbol_at(document: OpenDocument, offset: int) -> tuple[SymbolIndex, Occurrence] | None:
    index = document.symbols
    if index is None:
        return None
    occurrence = index.at(offset)
    return (index, occurrence) if occurrence is not None else None


def _in_parent(ls: HierServer, document: OpenDocument, offset: int) -> types.Location | None:
    """`parent NAME`, `reuse from NAME` and the OLD of `OLD -> NEW` name the parent's parts;
    go to them when the parent lies beside this file as NAME.hier."""
    tree = document.analysis.document
    if tree is None or document.path is None:
        return None
    parent: str | None = None
    wanted: str | None = None
    for item in tree.items:
        keyword = item.keyword.value
        if keyword in ("parent", "reuse") and item.name is not None:
            start, end = document.lines.span_offsets(item.name.span)
            if start <= offset <= end:
                parent = item.name.value
        if keyword == "reuse" and item.name is not None:
            for rule in item.rules:
                if rule.old is None or rule.new is None:
                    continue
                start, end = document.lines.span_offsets(rule.old.span)
                if start <= offset <= end:
                    parent, wanted = item.name.value, rule.old.value
    if parent is None:
        return None
    path = document.path.parent / f"{parent}.hier"
    uri = from_fs_path(str(path))
    if uri is None:
        return None
    other = ls.documents.get(uri)
    if other is None:
        try:
            text, _ = decode_source(read_source(path), str(path))
        except HierError:
            return None
        if text is None:
            return None
        other = OpenDocument(uri, text, None, ls.encoding)
    other_tree = other.analysis.document
    if other_tree is None:
        return types.Location(uri, other.range(0, 0))
    if wanted is None:
        return types.Location(uri, other.span_range(other_tree.name.span))
    index = other.symbols
    target = index.definitions.get(wanted) if index is not None else None
    if target is None:
        return None
    return types.Location(uri, other.range(target.occurrence.start, target.occurrence.end))


class _QuietRefusals(logging.Filter):
    """A refused rename is an answer, not a problem: pygls need not log its traceback."""

    def filter(self, record: logging.LogRecord) -> bool:
        error = record.exc_info[1] if record.exc_info else None
        return not isinstance(error, JsonRpcInvalidParams)


_WARM_UP = """hierarchy warm {
  instruction "pick the {object}"
  input Lang : text(tokens=8)
  module Object : category(red) <- Lang@label ~ slot(object)
  module CTRL : action(7) <- Object ~ action
  output CTRL
}
"""


def warm_up() -> None:
    """Build the parser and run every stage once, so the first request pays no start-up cost;
    then move what start-up made out of the collector's way (it stays for the whole run)."""
    format_text(_WARM_UP)
    document = OpenDocument("untitled:warm-up", _WARM_UP, None, UTF16)
    hover.tree_layers(document.symbols or SymbolIndex())
    completion.complete(_WARM_UP, _WARM_UP.index("<- ") + 3)
    gc.collect()
    gc.freeze()


def serve() -> bool:
    """Serve on stdin and stdout; True when the client shut the server down before `exit`."""
    logging.getLogger("pygls.protocol.json_rpc").addFilter(_QuietRefusals())
    server = create_server()
    warm_up()
    server.start_io()
    return server.shut_down


__all__ = ["HierServer", "OpenDocument", "check_new_name", "create_server", "serve"]
