"""Text -> syntax tree: the lark LALR parser and a tree of nodes that carry source spans."""

from __future__ import annotations

import re
from collections.abc import Callable
from contextvars import ContextVar
from dataclasses import dataclass, field
from functools import lru_cache
from importlib import resources

from lark import Lark, Token, Transformer, v_args
from lark.exceptions import UnexpectedCharacters, UnexpectedEOF, UnexpectedInput, UnexpectedToken

from automa_dsl.diagnostics import Diagnostic, Span

MAX_SOURCE_BYTES = 1 << 20
MAX_SYNTAX_ERRORS = 10

# Words for every terminal, so that a parse error reads "expected `->` or a name".
TERMINAL_WORDS: dict[str, str] = {
    "HIERARCHY": "`hierarchy`",
    "VERSION": "`version`",
    "PARENT": "`parent`",
    "INSTRUCTION": "`instruction`",
    "INPUT": "`input`",
    "MODULE": "`module`",
    "OUTPUT": "`output`",
    "REUSE": "`reuse`",
    "FROM": "`from`",
    "FREEZE": "`freeze`",
    "FINETUNE": "`finetune`",
    "REINIT": "`reinit`",
    "LBRACE": "`{`",
    "RBRACE": "`}`",
    "LPAR": "`(`",
    "RPAR": "`)`",
    "COLON": "`:`",
    "COMMA": "`,`",
    "EQUALS": "`=`",
    "AT": "`@`",
    "TILDE": "`~`",
    "STAR": "`*`",
    "ARROW_IN": "`<-`",
    "ARROW_MAP": "`->`",
    "NAME": "a name",
    "INT": "a number",
    "STRING": "a string",
    "$END": "the end of the file",
}
KEYWORD_TERMINALS = frozenset(
    "HIERARCHY VERSION PARENT INSTRUCTION INPUT MODULE OUTPUT REUSE FROM FREEZE FINETUNE REINIT".split()
)
ITEM_KEYWORDS = ("version", "parent", "instruction", "input", "module", "output", "reuse")
_ITEM_LINE = re.compile(r"^\s*(?:" + "|".join(ITEM_KEYWORDS) + r")\b")


# --- the syntax tree -------------------------------------------------------


@dataclass(frozen=True)
class Word:
    """A name or keyword as written, with its place."""

    value: str
    span: Span


@dataclass(frozen=True)
class TypeArg:
    """One argument of a type: `8`, `red` or `patch=8`."""

    value: int | str
    span: Span
    key: Word | None = None


@dataclass(frozen=True)
class TypeNode:
    """A type as written: `image(128, patch=8)`; `args` is None without parentheses."""

    name: Word
    args: tuple[TypeArg, ...] | None
    span: Span


@dataclass(frozen=True)
class SourceNode:
    """One source of a module, with its optional focus."""

    name: Word
    focus: Word | None
    span: Span


@dataclass(frozen=True)
class LabelNode:
    """A label as written: `~ detect(Top)`; `argument` is None without parentheses."""

    kind: Word
    argument: Word | None
    argument_is_string: bool
    span: Span


@dataclass(frozen=True)
class ReuseRuleNode:
    """`OLD -> NEW MODE`, `NAME MODE` or `* MODE`; `old` is None for `*`."""

    old: Word | None
    new: Word | None
    mode: Word
    span: Span


@dataclass(frozen=True)
class ItemNode:
    """One item of the hierarchy block; `keyword` says which fields are set."""

    keyword: Word
    span: Span
    name: Word | None = None
    number: int | None = None
    text: Word | None = None
    type: TypeNode | None = None
    sources: tuple[SourceNode, ...] | None = None
    sources_span: Span | None = None
    label: LabelNode | None = None
    doc: Word | None = None
    rules: tuple[ReuseRuleNode, ...] = ()


@dataclass(frozen=True)
class Comment:
    """A `#` comment: its text (with the `#`) and whether it stands on its own line."""

    text: str
    line: int
    column: int
    own_line: bool


@dataclass(frozen=True)
class Document:
    """The syntax tree of one file."""

    name: Word
    items: tuple[ItemNode, ...]
    span: Span
    end_line: int


@dataclass
class ParseResult:
    """What the parser made of a text: a tree (None if hopeless), comments, diagnostics."""

    document: Document | None
    comments: list[Comment] = field(default_factory=list)
    diagnostics: list[Diagnostic] = field(default_factory=list)


# --- parsing ---------------------------------------------------------------


# The lexer hands each comment to whichever parse is running in this context.
_COMMENT_SINK: ContextVar[Callable[[Token], None] | None] = ContextVar("comment_sink", default=None)


def _collect_comment(token: Token) -> Token:
    sink = _COMMENT_SINK.get()
    if sink is not None:
        sink(token)
    return token


@lru_cache(maxsize=1)
def _parser() -> Lark:
    grammar = resources.files("automa_dsl.grammars").joinpath("hier.lark").read_text("utf-8")
    return Lark(
        grammar,
        parser="lalr",
        lexer="contextual",
        propagate_positions=True,
        lexer_callbacks={"COMMENT": _collect_comment},
    )


def _span(item: Token | object) -> Span:
    meta = getattr(item, "meta", item)
    return Span(meta.line, meta.column, meta.end_line, meta.end_column)  # type: ignore[attr-defined]


def _word(token: Token) -> Word:
    return Word(str(token), _span(token))


def _unescape(token: Token, problems: list[Diagnostic]) -> str:
    """The value of a string literal; only `\\"` and `\\\\` are escapes."""
    body = str(token)[1:-1]
    out: list[str] = []
    index = 0
    while index < len(body):
        char = body[index]
        if char == "\\":
            nxt = body[index + 1]
            if nxt not in '"\\':
                column = token.column + 1 + index  # type: ignore[operator]
                problems.append(
                    Diagnostic(
                        "E001",
                        f"unknown escape `\\{nxt}` in a string",
                        Span.point(token.line, column, 2),  # type: ignore[arg-type]
                        hint='only `\\"` and `\\\\` are escapes; write the character itself',
                    )
                )
            out.append(nxt)
            index += 2
            continue
        out.append(char)
        index += 1
    return "".join(out)


@v_args(meta=True)
class _ToTree(Transformer):
    """Turns lark's parse tree into the typed syntax tree."""

    def __init__(self, problems: list[Diagnostic]) -> None:
        super().__init__()
        self.problems = problems

    def _string(self, token: Token) -> Word:
        return Word(_unescape(token, self.problems), _span(token))

    def name(self, meta, children):  # noqa: ANN001, ANN201
        return _word(children[0])

    def start(self, meta, children):  # noqa: ANN001, ANN201
        items = tuple(child for child in children[3:-1] if isinstance(child, ItemNode))
        return Document(children[1], items, _span(meta), children[-1].line)

    def version(self, meta, children):  # noqa: ANN001, ANN201
        return ItemNode(_word(children[0]), _span(meta), number=int(children[1]))

    def parent(self, meta, children):  # noqa: ANN001, ANN201
        return ItemNode(_word(children[0]), _span(meta), name=children[1])

    def instruction(self, meta, children):  # noqa: ANN001, ANN201
        return ItemNode(_word(children[0]), _span(meta), text=self._string(children[1]))

    def output(self, meta, children):  # noqa: ANN001, ANN201
        return ItemNode(_word(children[0]), _span(meta), name=children[1])

    def doc(self, meta, children):  # noqa: ANN001, ANN201
        return self._string(children[0])

    def input(self, meta, children):  # noqa: ANN001, ANN201
        doc = children[4] if len(children) > 4 else None
        return ItemNode(
            _word(children[0]), _span(meta), name=children[1], type=children[3], doc=doc
        )

    def module(self, meta, children):  # noqa: ANN001, ANN201
        sources = next((c for c in children[4:] if isinstance(c, tuple)), None)
        label = next((c for c in children[4:] if isinstance(c, LabelNode)), None)
        doc = next((c for c in children[4:] if isinstance(c, Word)), None)
        sources_span = None
        if sources is not None and sources:
            sources_span = Span(
                sources[0].span.line,
                sources[0].span.column,
                sources[-1].span.end_line,
                sources[-1].span.end_column,
            )
        return ItemNode(
            _word(children[0]),
            _span(meta),
            name=children[1],
            type=children[3],
            sources=sources,
            sources_span=sources_span,
            label=label,
            doc=doc,
        )

    def reuse(self, meta, children):  # noqa: ANN001, ANN201
        rules = tuple(c for c in children if isinstance(c, ReuseRuleNode))
        return ItemNode(_word(children[0]), _span(meta), name=children[2], rules=rules)

    def type(self, meta, children):  # noqa: ANN001, ANN201
        args = children[1] if len(children) > 1 else None
        return TypeNode(_word(children[0]), args, _span(meta))

    def type_args(self, meta, children):  # noqa: ANN001, ANN201
        return tuple(c for c in children if isinstance(c, TypeArg))

    def positional_int(self, meta, children):  # noqa: ANN001, ANN201
        return TypeArg(int(children[0]), _span(children[0]))

    def positional_name(self, meta, children):  # noqa: ANN001, ANN201
        return TypeArg(str(children[0]), _span(children[0]))

    def keyword_arg(self, meta, children):  # noqa: ANN001, ANN201
        return TypeArg(int(children[2]), _span(meta), key=_word(children[0]))

    def sources(self, meta, children):  # noqa: ANN001, ANN201
        return tuple(c for c in children if isinstance(c, SourceNode))

    def source(self, meta, children):  # noqa: ANN001, ANN201
        focus = children[1] if len(children) > 1 else None
        return SourceNode(children[0], focus, _span(meta))

    def focus(self, meta, children):  # noqa: ANN001, ANN201
        return _word(children[1])

    def label(self, meta, children):  # noqa: ANN001, ANN201
        argument, is_string = children[2] if len(children) > 2 else (None, False)
        return LabelNode(_word(children[1]), argument, is_string, _span(meta))

    def label_args(self, meta, children):  # noqa: ANN001, ANN201
        return children[1]

    def label_arg(self, meta, children):  # noqa: ANN001, ANN201
        token = children[0]
        if token.type == "STRING":
            return (self._string(token), True)
        return (_word(token), False)

    def rename_rule(self, meta, children):  # noqa: ANN001, ANN201
        return ReuseRuleNode(children[0], children[2], children[3], _span(meta))

    def name_rule(self, meta, children):  # noqa: ANN001, ANN201
        return ReuseRuleNode(children[0], None, children[1], _span(meta))

    def default_rule(self, meta, children):  # noqa: ANN001, ANN201
        return ReuseRuleNode(None, None, children[1], _span(meta))

    def mode(self, meta, children):  # noqa: ANN001, ANN201
        return _word(children[0])


def _describe(token: Token) -> str:
    if token.type == "$END":
        return "the end of the file"
    text = str(token)
    if len(text) > 30:
        text = text[:27] + "..."
    return f"`{text}`"


def _expected_words(expected: set[str] | frozenset[str] | list[str]) -> str:
    words = sorted({TERMINAL_WORDS.get(name, name.lower()) for name in expected if name})
    # Item keywords crowd the message; name them as one idea when they are all allowed.
    keyword_words = {TERMINAL_WORDS[k.upper()] for k in ITEM_KEYWORDS}
    if keyword_words <= set(words):
        words = [w for w in words if w not in keyword_words] + ["an item (`module`, `input`, ...)"]
    if not words:
        return "something else"
    if len(words) == 1:
        return words[0]
    return ", ".join(words[:-1]) + " or " + words[-1]


def _syntax_diagnostic(error: UnexpectedInput, text: str) -> Diagnostic:
    if isinstance(error, UnexpectedCharacters):
        char = text[error.pos_in_stream] if error.pos_in_stream < len(text) else ""
        span = Span.point(error.line, error.column)
        if char == '"':
            return Diagnostic(
                "E001",
                "unterminated string",
                span,
                hint='close the string with `"` on the same line',
            )
        shown = repr(char)[1:-1] if not char.isprintable() else char
        return Diagnostic(
            "E001",
            f"unexpected character `{shown}`",
            span,
            hint=f"expected {_expected_words(error.allowed or set())}",
        )
    if isinstance(error, UnexpectedToken):
        token = error.token
        if token.type == "$END":
            lines = text.splitlines() or [""]
            span = Span.point(len(lines), len(lines[-1]) + 1)
        else:
            span = Span(token.line, token.column, token.end_line, token.end_column)  # type: ignore[arg-type]
        expected = _expected_words(error.accepts or error.expected)
        message = f"expected {expected}, found {_describe(token)}"
        hint = None
        if token.type == "NAME" and "COMMA" in (error.accepts or error.expected):
            hint = "separate sources with `,`"
        elif token.type == "$END" and "RBRACE" in error.expected:
            hint = "close the hierarchy block with `}`"
        return Diagnostic("E001", message, span, hint=hint)
    if isinstance(error, UnexpectedEOF):
        lines = text.splitlines() or [""]
        return Diagnostic(
            "E001",
            "unexpected end of the file",
            Span.point(len(lines), len(lines[-1]) + 1),
        )
    return Diagnostic("E001", str(error).splitlines()[0], None)  # pragma: no cover


def _blank_broken_item(text: str, line: int) -> str | None:
    """Blank the item around `line` (keeping newlines) so that parsing can go on after it."""
    lines = text.split("\n")
    start = min(max(line - 1, 0), len(lines) - 1)
    while start > 0 and not _ITEM_LINE.match(lines[start]):
        start -= 1
    if start == 0 and not _ITEM_LINE.match(lines[0]):
        return None
    end = line  # first line after the error line
    while end < len(lines) and not _ITEM_LINE.match(lines[end]):
        if lines[end].strip() == "}" and end == len(lines) - 1:
            break
        end += 1
    if end >= len(lines):
        return None
    for index in range(start, end):
        lines[index] = " " * len(lines[index])
    return "\n".join(lines)


def _parse_once(
    text: str,
) -> tuple[object | None, list[Comment], list[Diagnostic], UnexpectedInput | None]:
    comments: list[Comment] = []
    renamed: list[Diagnostic] = []
    line_starts = _line_starts(text)

    def keep_comment(token: Token) -> None:
        start = line_starts[token.line - 1]  # type: ignore[operator]
        before = text[start : token.start_pos]
        comments.append(Comment(str(token), token.line, token.column, before.strip() == ""))  # type: ignore[arg-type]

    def on_error(error: UnexpectedInput) -> bool:
        # A keyword where a name belongs is E103, and parsing goes on as if it were a name.
        if isinstance(error, UnexpectedToken) and error.token.type in KEYWORD_TERMINALS:
            if "NAME" in error.expected:
                token = error.token
                renamed.append(
                    Diagnostic(
                        "E103",
                        f"`{token}` is a keyword and cannot be a name",
                        Span(token.line, token.column, token.end_line, token.end_column),  # type: ignore[arg-type]
                        hint=f"rename it, e.g. `{str(token).capitalize()}`",
                    )
                )
                error.interactive_parser.feed_token(Token.new_borrow_pos("NAME", str(token), token))
                return True
        raise error

    parser = _parser()
    reset = _COMMENT_SINK.set(keep_comment)
    try:
        tree = parser.parse(text, on_error=on_error)
    except UnexpectedInput as error:
        return None, comments, renamed, error
    finally:
        _COMMENT_SINK.reset(reset)
    return tree, comments, renamed, None


def _line_starts(text: str) -> list[int]:
    starts = [0]
    for index, char in enumerate(text):
        if char == "\n":
            starts.append(index + 1)
    return starts


def parse(text: str) -> ParseResult:
    """Parse `.hier` text into a syntax tree, collecting comments and syntax errors."""
    size = len(text.encode("utf-8", errors="surrogatepass"))
    if size > MAX_SOURCE_BYTES:
        return ParseResult(
            None,
            diagnostics=[
                Diagnostic(
                    "E001",
                    f"the file is {size:,} bytes; the limit is {MAX_SOURCE_BYTES:,}",
                    Span.point(1, 1),
                    hint="a hierarchy this large is almost certainly not hand-written; split it",
                )
            ],
        )
    tree, comments, problems, error = _parse_once(text)
    if error is None:
        string_problems: list[Diagnostic] = []
        document = _ToTree(string_problems).transform(tree)
        return ParseResult(document, comments, problems + string_problems)

    # Report further syntax errors by blanking the broken item and parsing again.
    diagnostics = problems + [_syntax_diagnostic(error, text)]
    current = text
    while len(diagnostics) < MAX_SYNTAX_ERRORS:
        line = diagnostics[-1].line
        blanked = _blank_broken_item(current, line)
        if blanked is None:
            break
        current = blanked
        _, _, more, next_error = _parse_once(current)
        diagnostics.extend(d for d in more if d not in diagnostics)
        if next_error is None:
            break
        follow_up = _syntax_diagnostic(next_error, current)
        if follow_up.line <= line:
            break
        diagnostics.append(follow_up)
    return ParseResult(None, comments, diagnostics)
