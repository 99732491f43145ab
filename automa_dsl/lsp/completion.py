"""Completion from the text around the cursor, so that it works on half-typed lines.

A file that is being typed seldom parses, so completion reads the text, not the tree:
the line (or the lines of the item) up to the cursor says what may come next, and the
`input` and `module` lines of the file say which names exist. Strings and comments are
blanked first, so a `~` or `<-` inside them is never taken for code.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from automa_dsl.builder import LABEL_KINDS
from automa_dsl.checker import ALLOWED_LABELS, instruction_slots
from automa_dsl.syntax import ITEM_KEYWORDS

Kind = Literal[
    "keyword", "input", "module", "type", "label", "mode", "slot", "hierarchy", "argument"
]

NAME = r"[A-Za-z_][A-Za-z0-9_]*"
_DECLARATION = re.compile(
    rf"^[ \t]*(input|module)[ \t]+({NAME})(?:[ \t]*:[ \t]*({NAME}))?", re.MULTILINE
)
_INSTRUCTION = re.compile(r'^[ \t]*instruction[ \t]+"((?:[^"\\\n]|\\.)*)"', re.MULTILINE)
_SOURCES = re.compile(rf"<-\s*({NAME}(?:\s*@\s*{NAME})?(?:\s*,\s*{NAME}(?:\s*@\s*{NAME})?)*)")
_SOURCE_NAME = re.compile(rf"({NAME})(?:\s*@\s*{NAME})?")
_PARENT = re.compile(rf"^[ \t]*parent[ \t]+({NAME})", re.MULTILINE)
_ITEM_START = re.compile(r"^\s*(?:" + "|".join(ITEM_KEYWORDS) + r"|hierarchy)\b")
_SINGLE_ITEMS = ("version", "parent", "instruction", "output", "reuse")
MODES = ("freeze", "finetune", "reinit")


@dataclass(frozen=True)
class Form:
    """How a type or label kind is written, its completion snippet, and what it means."""

    usage: str
    snippet: str
    meaning: str


TYPE_FORMS: dict[str, dict[str, Form]] = {
    "input": {
        "text": Form("text(tokens=N)", "text(tokens=${1:16})", "the instruction as N tokens"),
        "image": Form(
            "image(S, patch=P) or image(H, W, patch=P)",
            "image(${1:128}, patch=${2:16})",
            "an RGB image as (H/P)·(W/P) patch tokens",
        ),
        "vector": Form("vector(N)", "vector(${1:7})", "N reals as one token"),
    },
    "module": {
        "category": Form(
            "category(a, b, ...)",
            "category(${1:red, green})",
            "logits over the listed classes, cross-entropy loss",
        ),
        "point2d": Form("point2d", "point2d", "(u, v) in pixels of the image it attends to, L1"),
        "vector": Form("vector(N)", "vector(${1:7})", "N reals, MSE loss"),
        "action": Form(
            "action(N) or action(N, horizon=H)",
            "action(${1:7})",
            "the robot action, or a chunk of H future steps of it, L1 loss",
        ),
        "latent": Form("latent", "latent", "no head: an attention-only module, without a label"),
    },
}
LABEL_FORMS: dict[str, Form] = {
    "slot": Form(
        "slot(NAME)", "slot(${1})", "the word that fills `{NAME}` in each demo's instruction"
    ),
    "ask": Form(
        'ask("question")',
        'ask("${1}")',
        "an answer an LLM gives from the instruction, at labelling time",
    ),
    "detect": Form(
        "detect(MODULE)",
        "detect(${1})",
        "the pixel location of the object that a category module names",
    ),
    "field": Form(
        "field(KEY)", "field(${1})", "a recorded dataset field, as wide as the module's type"
    ),
    "action": Form("action", "action", "the demonstrated action"),
}
KEYWORD_DOCS: dict[str, str] = {
    "hierarchy": "a file's one hierarchy: `hierarchy NAME { ... }`",
    "version": "the author's revision number: `version N`",
    "parent": "the hierarchy this one grows from: `parent NAME`",
    "instruction": 'the language instruction pattern: `instruction "... {slot} ..."`',
    "input": "an observation stream: `input NAME : TYPE`",
    "module": "a sub-task module: `module NAME : TYPE <- SOURCES ~ LABEL`",
    "output": "the module whose head is the robot action: `output NAME`",
    "reuse": "how to start from the parent's weights: `reuse from NAME { RULES }`",
    "from": "`reuse from NAME`: the parent whose weights are reused",
    "freeze": "keep the parent's weights fixed",
    "finetune": "start from the parent's weights and train them",
    "reinit": "start fresh, whatever the parent had",
}


@dataclass(frozen=True)
class Candidate:
    """One completion: what to show, what to insert, and what it is."""

    label: str
    kind: Kind
    detail: str | None = None
    snippet: str | None = None  # an LSP snippet, for clients that take them
    sort: int = 0


@dataclass(frozen=True)
class Declared:
    """An `input` or `module` line of the text."""

    name: str
    kind: Literal["input", "module"]
    type: str | None
    line: int  # from 0
    sources: tuple[str, ...] = ()


def declarations(text: str) -> list[Declared]:
    """The inputs and modules declared in a text, whether or not it parses."""
    found = []
    line = 0
    last = 0
    for match in _DECLARATION.finditer(text):
        line += text.count("\n", last, match.start())
        last = match.start()
        end = text.find("\n", match.end())
        rest = blank_strings_and_comments(text[match.end() : end if end >= 0 else len(text)])[0]
        sources = _SOURCES.search(rest)
        names = tuple(_SOURCE_NAME.findall(sources.group(1))) if sources else ()
        kind: Literal["input", "module"] = "input" if match.group(1) == "input" else "module"
        found.append(Declared(match.group(2), kind, match.group(3), line, names))
    return found


def dependents(name: str, declared: list[Declared]) -> set[str]:
    """The modules that read `name`, directly or through other modules."""
    readers: dict[str, list[str]] = {}
    for item in declared:
        for source in item.sources:
            readers.setdefault(source, []).append(item.name)
    found: set[str] = set()
    todo = [name]
    while todo:
        for reader in readers.get(todo.pop(), ()):
            if reader not in found:
                found.add(reader)
                todo.append(reader)
    return found


def blank_strings_and_comments(line: str) -> tuple[str, bool]:
    """The line with string contents blanked and its comment cut; and whether it ends inside
    a string or a comment (so the end of the line is not code)."""
    if '"' not in line and "#" not in line:
        return line, False
    out: list[str] = []
    in_string = False
    index = 0
    while index < len(line):
        char = line[index]
        if in_string:
            if char == "\\":
                out.append("  "[: len(line[index : index + 2])])
                index += 2
                continue
            if char == '"':
                in_string = False
                out.append('"')
            else:
                out.append(" ")
        elif char == '"':
            in_string = True
            out.append('"')
        elif char == "#":
            return "".join(out), True
        else:
            out.append(char)
        index += 1
    return "".join(out), in_string


def _code_before(text: str) -> str:
    return "\n".join(blank_strings_and_comments(line)[0] for line in text.split("\n"))


def _item_prefix(lines: list[str]) -> str:
    """The code of the current item up to the cursor: the current line, joined with the lines
    before it while the item goes on over several lines."""
    prefix = lines[-1]
    index = len(lines) - 1
    while index > 0 and not _ITEM_START.match(prefix):
        previous = lines[index - 1].rstrip()
        stripped = prefix.lstrip()
        continues = stripped[:1] in ("<", "~", ",", ":", "@", "(") or previous.endswith(
            (",", "<-", ":", "~", "(", "@")
        )
        if not continues or not previous.strip():
            break
        prefix = previous + " " + stripped
        index -= 1
    return prefix


def complete(
    text: str, offset: int, folder: Path | None = None, own_stem: str | None = None
) -> list[Candidate]:
    """What may be written at `offset` of `text`."""
    before = text[:offset]
    line_start = before.rfind("\n") + 1
    current, not_code = blank_strings_and_comments(before[line_start:])
    if not_code:
        return []
    earlier = _code_before(before[:line_start]).split("\n") if line_start else []
    prefix = _item_prefix([*earlier[:-1], current] if earlier else [current])
    code_before = "\n".join([*earlier[:-1], current])
    declared = declarations(text)
    current_line = before.count("\n")

    if not re.search(r"\bhierarchy\b", code_before):
        if re.fullmatch(rf"\s*(?:{NAME})?", prefix):
            return [
                Candidate(
                    "hierarchy",
                    "keyword",
                    KEYWORD_DOCS["hierarchy"],
                    "hierarchy ${1:name} {\n  $0\n}",
                )
            ]
        return []

    reuse = list(re.finditer(r"\breuse\b[^{}]*\{", code_before))
    if reuse and "}" not in code_before[reuse[-1].end() :]:
        return _reuse_rule(prefix, declared)

    if re.fullmatch(rf"\s*(?:{NAME})?", prefix):
        return _item_keywords(text, current_line)

    item = re.match(rf"\s*(input|module)\b\s*({NAME})?", prefix)
    if item:
        own = next(
            (d for d in declared if d.line == current_line and d.name == item.group(2)), None
        )
        if own is None:
            own = next((d for d in declared if d.name == item.group(2)), None)
        return _in_item(prefix, item.group(1), item.group(2), own, declared, text)

    if re.fullmatch(rf"\s*output\s+(?:{NAME})?", prefix):
        actions = [d for d in declared if d.kind == "module" and d.type == "action"]
        pool = actions or [d for d in declared if d.kind == "module"]
        return [_name(d, i) for i, d in enumerate(pool)]
    if re.fullmatch(rf"\s*parent\s+(?:{NAME})?", prefix):
        return _hierarchies(folder, own_stem, None)
    if re.fullmatch(rf"\s*reuse\s+(?:{NAME})?", prefix) and "from" not in prefix:
        return [Candidate("from", "keyword", KEYWORD_DOCS["from"])]
    if re.fullmatch(rf"\s*reuse\s+from\s+(?:{NAME})?", prefix):
        parent = _PARENT.search(text)
        return _hierarchies(folder, own_stem, parent.group(1) if parent else None)
    return []


def _name(declared: Declared, order: int) -> Candidate:
    what = f"{declared.kind} : {declared.type}" if declared.type else declared.kind
    return Candidate(declared.name, declared.kind, what, sort=order)


def _item_keywords(text: str, current_line: int) -> list[Candidate]:
    given = set()
    for number, line in enumerate(text.split("\n")):
        code = blank_strings_and_comments(line)[0]
        match = re.match(r"\s*(" + "|".join(_SINGLE_ITEMS) + r")\b", code)
        if match and number != current_line:
            given.add(match.group(1))
    return [
        Candidate(keyword, "keyword", KEYWORD_DOCS[keyword], sort=order)
        for order, keyword in enumerate(ITEM_KEYWORDS)
        if keyword not in given
    ]


def _in_item(
    prefix: str,
    keyword: str,
    name: str | None,
    own: Declared | None,
    declared: list[Declared],
    text: str,
) -> list[Candidate]:
    if re.fullmatch(rf"\s*{keyword}\s*(?:{NAME})?", prefix):
        return []  # a new name is being written
    if re.search(rf":\s*(?:{NAME})?$", prefix) and "<-" not in prefix and "~" not in prefix:
        return [
            Candidate(type_name, "type", form.meaning, form.snippet, order)
            for order, (type_name, form) in enumerate(TYPE_FORMS[keyword].items())
        ]
    arguments = re.search(rf":\s*({NAME})\s*\(([^()]*)$", prefix)
    if arguments and "<-" not in prefix:
        return _type_arguments(arguments.group(1), arguments.group(2))
    if keyword != "module":
        return []
    tilde = prefix.rfind("~")
    if tilde >= 0:
        label = prefix[tilde + 1 :]
        if re.fullmatch(rf"\s*(?:{NAME})?", label):
            type_name = own.type if own is not None else None
            allowed = ALLOWED_LABELS.get(type_name or "", LABEL_KINDS)
            return [
                Candidate(
                    kind, "label", LABEL_FORMS[kind].meaning, LABEL_FORMS[kind].snippet, order
                )
                for order, kind in enumerate(LABEL_KINDS)
                if kind in allowed
            ]
        if re.fullmatch(rf"\s*detect\s*\(\s*(?:{NAME})?", label):
            categories = [
                d
                for d in declared
                if d.kind == "module" and d.type == "category" and d.name != name
            ]
            return [_name(d, i) for i, d in enumerate(categories)]
        if re.fullmatch(rf"\s*slot\s*\(\s*(?:{NAME})?", label):
            instruction = _INSTRUCTION.search(text)
            slots = instruction_slots(instruction.group(1)) if instruction else []
            return [
                Candidate(slot, "slot", f"fills `{{{slot}}}` in the instruction", sort=i)
                for i, slot in enumerate(dict.fromkeys(slots))
            ]
        return []
    arrow = prefix.find("<-")
    if arrow < 0:
        return []
    sources = prefix[arrow + 2 :]
    if re.search(rf"@\s*(?:{NAME})?$", sources):
        return [Candidate("label", "keyword", "look at the part that holds this module's label")]
    if re.fullmatch(rf"(?:\s*{NAME}(?:\s*@\s*{NAME})?\s*,)*\s*(?:{NAME})?", sources):
        listed = set(re.findall(rf"({NAME})(?:\s*@\s*{NAME})?\s*,", sources))
        # A module that reads this one (directly or not) would close a cycle.
        barred = listed | (dependents(name, declared) if name else set())
        pool = [d for d in declared if d.name != name and d.name not in barred]
        # Inputs first, then modules, each in file order.
        pool.sort(key=lambda d: d.kind != "input")
        return [_name(d, i) for i, d in enumerate(pool)]
    return []


def _type_arguments(type_name: str, written: str) -> list[Candidate]:
    keys = {"text": ("tokens",), "image": ("patch",), "action": ("horizon",)}.get(type_name, ())
    if not re.search(rf"(?:^|,)\s*(?:{NAME})?$", written):
        return []
    if type_name == "action" and "," not in written:
        return []
    return [
        Candidate(f"{key}=", "argument", None, f"{key}=${{1}}")
        for key in keys
        if f"{key}=" not in written.replace(" ", "")
    ]


def _reuse_rule(prefix: str, declared: list[Declared]) -> list[Candidate]:
    line = prefix.lstrip()
    names = [_name(d, i) for i, d in enumerate(declared)]
    if re.fullmatch(rf"(?:{NAME})?", line):
        return [*names, Candidate("*", "keyword", "the rule for what no other rule names")]
    if re.fullmatch(rf"{NAME}\s*->\s*(?:{NAME})?", line):
        return names
    if re.fullmatch(rf"(?:{NAME}\s*->\s*{NAME}|{NAME}|\*)\s+(?:{NAME})?", line):
        return [Candidate(mode, "mode", KEYWORD_DOCS[mode], sort=i) for i, mode in enumerate(MODES)]
    return []


def _hierarchies(folder: Path | None, own_stem: str | None, first: str | None) -> list[Candidate]:
    if folder is None:
        return [Candidate(first, "hierarchy", "the parent")] if first else []
    try:
        stems = sorted(path.stem for path in folder.glob("*.hier") if path.is_file())
    except OSError:
        stems = []
    if first is not None and first not in stems:
        stems.insert(0, first)
    stems.sort(key=lambda stem: stem != first)
    return [
        Candidate(stem, "hierarchy", f"{stem}.hier", sort=i)
        for i, stem in enumerate(stems)
        if stem != own_stem
    ]


__all__ = ["Candidate", "Declared", "complete", "declarations"]
