"""Text -> syntax tree: the lark LALR parser and a tree of nodes that carry source spans."""

from __future__ import annotations

import bisect
import re
from collections.abc import Collection, Iterator
from contextvars import ContextVar
from dataclasses import dataclass, field
from functools import lru_cache
from importlib import resources
from typing import Any, NamedTuple, Protocol

from lark import Lark, Token, Transformer
from lark.common import LexerConf
from lark.exceptions import UnexpectedInput, UnexpectedToken
from lark.lexer import Lexer, LexerState, PatternStr

from automa_dsl.diagnostics import Diagnostic, Span, did_you_mean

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
    "HIERARCHY VERSION PARENT INSTRUCTION INPUT MODULE OUTPUT REUSE FROM "
    "FREEZE FINETUNE REINIT".split()
)
ITEM_KEYWORDS = ("version", "parent", "instruction", "input", "module", "output", "reuse")
_ITEM_TERMINALS = frozenset(keyword.upper() for keyword in ITEM_KEYWORDS)
_MODE_TERMINALS = frozenset({"FREEZE", "FINETUNE", "REINIT"})
_ITEM_LINE = re.compile(r"^\s*(?:" + "|".join(ITEM_KEYWORDS) + r")\b")


# --- the syntax tree -------------------------------------------------------


class Word(NamedTuple):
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

# Integers are at most nine digits: far beyond any real size, and never slow to convert.
MAX_NUMBER = 999_999_999


class _Spanned(Protocol):
    @property
    def span(self) -> Span: ...


def _token_span(token: Token) -> Span:
    # lark's lexer sets every position; the types allow None for tokens made by hand.
    return Span(token.line or 1, token.column or 1, token.end_line or 1, token.end_column or 1)


def _place(part: Token | _Spanned) -> Span:
    return _token_span(part) if isinstance(part, Token) else part.span


def _spanning(first: Token | _Spanned, last: Token | _Spanned) -> Span:
    start, end = _place(first), _place(last)
    return Span(start.line, start.column, end.end_line, end.end_column)


def _word(token: Token) -> Word:
    return Word(str(token), _token_span(token))


@dataclass
class _Collector:
    """What one parse gathers besides the tree: comments, and problems inside tokens."""

    text: str
    comments: list[Comment] = field(default_factory=list)
    comment_starts: list[int] = field(default_factory=list)
    comment_ends: list[int] = field(default_factory=list)
    problems: list[Diagnostic] = field(default_factory=list)

    def add_comment(self, token: Token) -> None:
        span = _token_span(token)
        start, end = token.start_pos or 0, token.end_pos or 0
        line_start = self.text.rfind("\n", 0, start) + 1
        own_line = self.text[line_start:start].strip() == ""
        self.comments.append(Comment(str(token), span.line, span.column, own_line))
        self.comment_starts.append(start)
        self.comment_ends.append(end)

    def previous_token_end(self, position: int) -> tuple[int, int] | None:
        """Line and column just after the last token before `position` (comments skipped)."""
        text = self.text
        index = position
        while index > 0:
            if text[index - 1] in " \t\f\r\n":
                index -= 1
                continue
            nearest = bisect.bisect_left(self.comment_starts, index) - 1
            if nearest >= 0 and self.comment_ends[nearest] >= index:
                index = self.comment_starts[nearest]
                continue
            break
        if index == 0:
            return None
        line_start = text.rfind("\n", 0, index) + 1
        return text.count("\n", 0, index) + 1, index - line_start + 1


# The lexer and the tree builder hand what they find to whichever parse runs in this context.
_COLLECTOR: ContextVar[_Collector | None] = ContextVar("hier_collector", default=None)


def _collect_comment(token: Token) -> Token:
    collector = _COLLECTOR.get()
    if collector is not None:
        collector.add_comment(token)
    return token


def _problem(diagnostic: Diagnostic) -> None:
    collector = _COLLECTOR.get()
    if collector is not None:
        collector.problems.append(diagnostic)


def _number(token: Token) -> int:
    digits = str(token)
    if len(digits) > len(str(MAX_NUMBER)):
        _problem(
            Diagnostic(
                "E001",
                f"the number `{digits[:12]}...` is too large",
                _token_span(token),
                hint=f"numbers are at most {MAX_NUMBER:,}",
            )
        )
        return MAX_NUMBER
    return int(digits)


def _string(token: Token) -> Word:
    """The value of a string literal; only `\\"` and `\\\\` are escapes."""
    body = str(token)[1:-1]
    out: list[str] = []
    index = 0
    while index < len(body):
        char = body[index]
        if char == "\\":
            escaped = body[index + 1]
            if escaped not in '"\\':
                _problem(
                    Diagnostic(
                        "E001",
                        f"unknown escape `\\{printable(escaped)}` in a string",
                        Span.point(token.line or 1, (token.column or 1) + 1 + index, 2),
                        hint='only `\\"` and `\\\\` are escapes; write the character itself',
                    )
                )
            out.append(escaped)
            index += 2
            continue
        out.append(char)
        index += 1
    return Word("".join(out), _token_span(token))


def printable(text: str) -> str:
    """`text` with control and other unprintable characters escaped, safe for a terminal."""
    if text.isprintable():
        return text
    return "".join(char if char.isprintable() else repr(char)[1:-1] for char in text)


@dataclass(frozen=True)
class _Arguments:
    """A parenthesised argument list and its closing `)`."""

    values: tuple[Any, ...]
    close: Token


class _ToTree(Transformer[Token, Document]):
    """Builds the typed syntax tree while lark parses (an inline LALR transformer)."""

    def start(self, children: list[Any]) -> Document:
        items = tuple(child for child in children if isinstance(child, ItemNode))
        return Document(
            _word(children[1]), items, _spanning(children[0], children[-1]), children[-1].line
        )

    def version(self, children: list[Any]) -> ItemNode:
        keyword, number = children
        return ItemNode(_word(keyword), _spanning(keyword, number), number=_number(number))

    def parent(self, children: list[Any]) -> ItemNode:
        keyword, name = children
        return ItemNode(_word(keyword), _spanning(keyword, name), name=_word(name))

    def output(self, children: list[Any]) -> ItemNode:
        keyword, name = children
        return ItemNode(_word(keyword), _spanning(keyword, name), name=_word(name))

    def instruction(self, children: list[Any]) -> ItemNode:
        keyword, text = children
        return ItemNode(_word(keyword), _spanning(keyword, text), text=_string(text))

    def doc(self, children: list[Any]) -> Word:
        return _string(children[0])

    def input(self, children: list[Any]) -> ItemNode:
        keyword, name, _colon, input_type, *rest = children
        doc = rest[0] if rest else None
        return ItemNode(
            _word(keyword),
            _spanning(keyword, children[-1]),
            name=_word(name),
            type=input_type,
            doc=doc,
        )

    def module(self, children: list[Any]) -> ItemNode:
        keyword, name, _colon, module_type, *rest = children
        # The sources are a plain tuple (a Word is a named tuple, so compare the type exactly).
        last = children[-1][-1] if type(children[-1]) is tuple else children[-1]
        sources = next((c for c in rest if type(c) is tuple), None)
        label = next((c for c in rest if isinstance(c, LabelNode)), None)
        doc = next((c for c in rest if isinstance(c, Word)), None)
        sources_span = _spanning(sources[0], sources[-1]) if sources else None
        return ItemNode(
            _word(keyword),
            _spanning(keyword, last),
            name=_word(name),
            type=module_type,
            sources=sources,
            sources_span=sources_span,
            label=label,
            doc=doc,
        )

    def reuse(self, children: list[Any]) -> ItemNode:
        rules = tuple(c for c in children if isinstance(c, ReuseRuleNode))
        return ItemNode(
            _word(children[0]),
            _spanning(children[0], children[-1]),
            name=_word(children[2]),
            rules=rules,
        )

    def type(self, children: list[Any]) -> TypeNode:
        name = children[0]
        if len(children) == 1:
            return TypeNode(_word(name), None, _token_span(name))
        arguments: _Arguments = children[1]
        return TypeNode(_word(name), arguments.values, _spanning(name, arguments.close))

    def type_args(self, children: list[Any]) -> _Arguments:
        values = tuple(c for c in children if isinstance(c, TypeArg))
        return _Arguments(values, children[-1])

    def positional_int(self, children: list[Any]) -> TypeArg:
        return TypeArg(_number(children[0]), _token_span(children[0]))

    def positional_name(self, children: list[Any]) -> TypeArg:
        return TypeArg(str(children[0]), _token_span(children[0]))

    def keyword_arg(self, children: list[Any]) -> TypeArg:
        key, _equals, value = children
        return TypeArg(_number(value), _spanning(key, value), key=_word(key))

    def sources(self, children: list[Any]) -> tuple[SourceNode, ...]:
        return tuple(c for c in children if isinstance(c, SourceNode))

    def source(self, children: list[Any]) -> SourceNode:
        name = _word(children[0])
        focus = children[1] if len(children) > 1 else None
        return SourceNode(name, focus, _spanning(name, focus or name))

    def focus(self, children: list[Any]) -> Word:
        return _word(children[1])

    def label(self, children: list[Any]) -> LabelNode:
        tilde, kind = children[0], children[1]
        if len(children) == 2:
            return LabelNode(_word(kind), None, False, _spanning(tilde, kind))
        arguments: _Arguments = children[2]
        argument, is_string = arguments.values
        return LabelNode(_word(kind), argument, is_string, _spanning(tilde, arguments.close))

    def label_args(self, children: list[Any]) -> _Arguments:
        return _Arguments(children[1], children[2])

    def label_arg(self, children: list[Any]) -> tuple[Word, bool]:
        token = children[0]
        if token.type == "STRING":
            return (_string(token), True)
        return (_word(token), False)

    def rename_rule(self, children: list[Any]) -> ReuseRuleNode:
        old, _arrow, new, mode = children
        return ReuseRuleNode(_word(old), _word(new), mode, _spanning(old, mode))

    def name_rule(self, children: list[Any]) -> ReuseRuleNode:
        name, mode = children
        return ReuseRuleNode(_word(name), None, mode, _spanning(name, mode))

    def default_rule(self, children: list[Any]) -> ReuseRuleNode:
        star, mode = children
        return ReuseRuleNode(None, None, mode, _spanning(star, mode))

    def mode(self, children: list[Any]) -> Word:
        return _word(children[0])


class BadCharacter(Exception):
    """The lexer met a character that starts no token."""

    def __init__(self, text: str, position: int, line: int, column: int) -> None:
        super().__init__(f"unexpected character at {line}:{column}")
        self.text = text
        self.position = position
        self.line = line
        self.column = column


class _HierLexer(Lexer):
    """One regular expression over the grammar's own terminals, with line and column counts.

    lark's lexers keep more state per token; this one is twice as fast, and it reads
    its terminals from hier.lark so the grammar stays the one definition of the tokens.
    """

    def __init__(self, lexer_conf: LexerConf) -> None:
        # `lex` skips whitespace and hands comments to the collector by name.
        if set(lexer_conf.ignore) != {"WHITESPACE", "COMMENT"}:
            raise ValueError("hier.lark must ignore exactly WHITESPACE and COMMENT")
        # Patterns first (NAME excludes the keywords itself), then literals, longest first.
        terminals = sorted(
            lexer_conf.terminals,
            key=lambda t: (isinstance(t.pattern, PatternStr), -len(t.pattern.value)),
        )
        self.scanner = re.compile(
            "|".join(f"(?P<{t.name}>{t.pattern.to_regexp()})" for t in terminals)
        )

    # lark hands over its lexer state, so that parsing can resume after an E103 rename.
    __future_interface__ = 2

    def lex(self, lexer_state: LexerState, parser_state: Any) -> Iterator[Token]:
        match = self.scanner.match
        source = lexer_state.text  # a TextSlice over the whole text
        data: str = source.text
        size: int = source.end
        counter = lexer_state.line_ctr
        # Resume where the state says (after an E103 rename, see `_resume_after`).
        position, line, line_start = counter.char_pos, counter.line, counter.line_start_pos
        while position < size:
            found = match(data, position)
            if found is None:
                raise BadCharacter(data, position, line, position - line_start + 1)
            kind = found.lastgroup or ""
            end = found.end()
            if kind == "WHITESPACE":
                newlines = data.count("\n", position, end)
                if newlines:
                    line += newlines
                    line_start = data.rfind("\n", position, end) + 1
                position = end
                continue
            # Only whitespace spans lines: comments and strings end at the line's end.
            column = position - line_start + 1
            token = Token(
                kind, found.group(), position, line, column, line, column + end - position, end
            )
            position = end
            if kind == "COMMENT":
                _collect_comment(token)
            else:
                yield token


def _resume_after(lexer_state: LexerState, token: Token) -> None:
    """Point lark's lexer state just past `token`, where the next `lex` call starts."""
    counter = lexer_state.line_ctr
    end = token.end_pos or 0
    counter.char_pos = end
    counter.line = token.end_line or 1
    counter.column = token.end_column or 1
    counter.line_start_pos = end - counter.column + 1
    lexer_state.last_token = token


@lru_cache(maxsize=1)
def _parser() -> Lark:
    grammar = resources.files("automa_dsl.grammars").joinpath("hier.lark").read_text("utf-8")
    # Positions come from the tokens, so lark need not propagate them; building the
    # tree inline (no intermediate lark tree) roughly halves the parse time.
    return Lark(grammar, parser="lalr", lexer=_HierLexer, transformer=_ToTree())


# --- syntax errors -----------------------------------------------------------


def _describe(token: Token) -> str:
    if token.type == "$END":
        return "the end of the file"
    text = str(token)
    if len(text) > 30:
        text = text[:27] + "..."
    return f"`{printable(text)}`"


def _expected_words(expected: Collection[str]) -> str:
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


def _token_hint(token: Token, expected: Collection[str], end_line: int | None) -> str | None:
    """A fix for the common slips: a misspelt keyword, a missing comma, text after the block."""
    if token.type == "NAME":
        value = str(token)
        if "HIERARCHY" in expected:
            return did_you_mean(value, ["hierarchy"]) or "a file starts with `hierarchy NAME {`"
        if "COMMA" in expected and ("TILDE" in expected or "AT" in expected):
            return "separate sources with `,`"
        if "MODULE" in expected:
            return did_you_mean(value, list(ITEM_KEYWORDS)) or (
                "each item starts with a keyword: " + ", ".join(f"`{k}`" for k in ITEM_KEYWORDS)
            )
        if "COMMA" in expected:
            return "separate arguments with `,`"
        if "FREEZE" in expected:
            return did_you_mean(value, ["freeze", "finetune", "reinit"]) or (
                "end each reuse rule with its mode: `freeze`, `finetune` or `reinit`"
            )
    if token.type == "$END" and "RBRACE" in expected:
        return "close the hierarchy block with `}`"
    if set(expected) == {"$END"}:
        where = f" on line {end_line}" if end_line else ""
        if token.type == "HIERARCHY":
            return "a file holds one hierarchy; put this one in a file of its own"
        return f"the hierarchy's block ended{where}; move this inside it or remove it"
    return None


_CHARACTER_HINTS = {
    "'": 'strings use double quotes: `"..."`',
    "-": "sources follow `<-`; a reuse rename is `OLD -> NEW MODE`",
    "<": "sources follow `<-`",
    "[": "type arguments go in `(...)`",
    "]": "type arguments go in `(...)`",
    ";": "items end at the end of the line; remove the `;`",
}


def _syntax_diagnostic(error: UnexpectedInput | BadCharacter, collector: _Collector) -> Diagnostic:
    text = collector.text
    if isinstance(error, BadCharacter):
        char = text[error.position]
        span = Span.point(error.line, error.column)
        if char == '"':
            return Diagnostic(
                "E001",
                "unterminated string",
                span,
                hint='close the string with `"` on the same line (strings are one line)',
            )
        following = text[error.position + 1 : error.position + 2]
        if char in "+-" and following.isdigit():
            hint: str | None = "numbers have no sign; write the number alone"
        elif char.isalpha():
            hint = "names use ASCII letters, digits and `_`"
        else:
            hint = _CHARACTER_HINTS.get(char)
        return Diagnostic("E001", f"unexpected character `{printable(char)}`", span, hint=hint)
    if isinstance(error, UnexpectedToken):
        token = error.token
        expected = set(error.accepts or error.expected)
        words = _expected_words(expected)
        end_line = None
        if set(expected) == {"$END"}:
            before = collector.previous_token_end(token.start_pos)
            end_line = before[0] if before else None
        hint = _token_hint(token, expected, end_line)
        if token.type == "$END":
            before = collector.previous_token_end(len(text))
            line, column = before or (1, 1)
            return Diagnostic(
                "E001",
                f"expected {words}, found the end of the file",
                Span.point(line, column),
                hint,
            )
        before = collector.previous_token_end(token.start_pos)
        # A token on a later line that starts an item (or a reuse rule that lacks its mode)
        # means the line before is unfinished.
        starts_an_item = (
            token.type in _ITEM_TERMINALS or token.type == "RBRACE" or expected <= _MODE_TERMINALS
        )
        if before is not None and before[0] < token.line and starts_an_item and end_line is None:
            # What is missing belongs at the end of the line before, not on the next item.
            return Diagnostic(
                "E001",
                f"expected {words}, found {_describe(token)} on line {token.line}",
                Span.point(*before),
                hint,
            )
        return Diagnostic(
            "E001", f"expected {words}, found {_describe(token)}", _token_span(token), hint
        )
    line, column = collector.previous_token_end(len(text)) or (1, 1)
    return Diagnostic("E001", "unexpected end of the file", Span.point(line, column))


def _error_place(error: UnexpectedInput | BadCharacter) -> tuple[int, int] | None:
    """Where the parser stopped, or None at the end of the file."""
    if isinstance(error, UnexpectedToken):
        if error.token.type == "$END":
            return None
        return error.token.line, error.token.column
    if isinstance(error, BadCharacter):
        return error.line, error.column
    return None


def _broken_item(lines: list[str], line: int, column: int) -> tuple[int, int] | None:
    """The lines [start, end) of the item that holds a syntax error, or None to stop."""
    closing = next(
        (i for i in range(len(lines) - 1, -1, -1) if lines[i].lstrip().startswith("}")), None
    )
    error = line - 1
    if closing is None or error > closing:
        return None
    anchor = error
    at_line_start = lines[error][: column - 1].strip() == ""
    # An error on the first token of an item (or of the final `}`) means the item before it
    # is unfinished: `detect(Object` followed by the next `module` line.
    if at_line_start and (error == closing or _ITEM_LINE.match(lines[error])):
        anchor = error - 1
    if anchor >= closing:
        return None
    start = anchor
    while start >= 0 and not _ITEM_LINE.match(lines[start]):
        start -= 1
    if start < 0:
        return None
    end = start + 1
    while end < closing and not _ITEM_LINE.match(lines[end]):
        end += 1
    return start, end


@dataclass
class _Attempt:
    tree: Document | None
    collector: _Collector
    renamed: list[Diagnostic]
    error: UnexpectedInput | BadCharacter | None


MAX_KEYWORD_RENAMES = 100


def _starts_line(text: str, token: Token) -> bool:
    # An item keyword that starts a line is the next item, not a misused name.
    start = token.start_pos or 0
    return text[text.rfind("\n", 0, start) + 1 : start].strip() == ""


def _parse_once(text: str) -> _Attempt:
    collector = _Collector(text)
    renamed: list[Diagnostic] = []

    def on_error(error: UnexpectedInput) -> bool:
        # A keyword where a name belongs is E103, and parsing goes on as if it were a name.
        if (
            isinstance(error, UnexpectedToken)
            and error.token.type in KEYWORD_TERMINALS
            and "NAME" in error.expected
            and (not _starts_line(text, error.token) or "STAR" in error.expected)
            and len(renamed) < MAX_KEYWORD_RENAMES
        ):
            token = error.token
            renamed.append(
                Diagnostic(
                    "E103",
                    f"`{token}` is a keyword and cannot be a name",
                    _token_span(token),
                    hint=f"rename it, e.g. `{str(token).capitalize()}`",
                )
            )
            error.interactive_parser.feed_token(Token.new_borrow_pos("NAME", str(token), token))
            lexer_state = error.interactive_parser.lexer_thread.state
            if lexer_state is not None:
                _resume_after(lexer_state, token)
            return True
        raise error

    reset = _COLLECTOR.set(collector)
    try:
        tree = _parser().parse(text, on_error=on_error)
    except (UnexpectedInput, BadCharacter) as error:
        return _Attempt(None, collector, renamed, error)
    finally:
        _COLLECTOR.reset(reset)
    return _Attempt(tree, collector, renamed, None)  # type: ignore[arg-type]


def _too_large(text: str) -> Diagnostic | None:
    if len(text) * 4 <= MAX_SOURCE_BYTES:
        return None
    size = len(text.encode("utf-8", errors="surrogatepass"))
    if size <= MAX_SOURCE_BYTES:
        return None
    return Diagnostic(
        "E001",
        f"the file is {size:,} bytes; the limit is {MAX_SOURCE_BYTES:,}",
        Span.point(1, 1),
        hint="a hierarchy this large is almost certainly not hand-written; split it",
    )


def parse(text: str) -> ParseResult:
    """Parse `.hier` text into a syntax tree, collecting comments and syntax errors."""
    too_large = _too_large(text)
    if too_large is not None:
        return ParseResult(None, diagnostics=[too_large])
    first = _parse_once(text)
    if first.error is None:
        return ParseResult(
            first.tree, first.collector.comments, first.renamed + first.collector.problems
        )

    # Report more syntax errors: blank the broken item and parse again, but only count
    # errors past what was blanked, so that one slip never reports a cascade.
    diagnostics = list(first.renamed)
    attempt = first
    blanked_until = 0
    current = text
    while attempt.error is not None and len(diagnostics) < MAX_SYNTAX_ERRORS:
        place = _error_place(attempt.error)
        if attempt is not first and place is not None and place[0] <= blanked_until:
            break
        diagnostics.append(_syntax_diagnostic(attempt.error, attempt.collector))
        if place is None:
            break
        lines = current.split("\n")
        region = _broken_item(lines, *place)
        if region is None:
            break
        # Items before the broken one parsed already: blank them too, so the next parse is short.
        first_item = next(i for i in range(len(lines)) if _ITEM_LINE.match(lines[i]))
        start, end = region
        lines[min(first_item, start) : end] = [""] * (end - min(first_item, start))
        current = "\n".join(lines)
        blanked_until = end
        attempt = _parse_once(current)
        diagnostics.extend(d for d in attempt.renamed if d not in diagnostics)
    return ParseResult(None, first.collector.comments, diagnostics)
