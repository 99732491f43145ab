"""Typed hierarchy -> checked graph: every rule of the language's section 4, with networkx."""

from __future__ import annotations

import math
import re
from collections import Counter
from dataclasses import dataclass

import networkx as nx

from automa_dsl.builder import SourceMap
from automa_dsl.diagnostics import Diagnostic, HierError, Span, did_you_mean, sort_key
from automa_dsl.model import (
    KEYWORDS,
    ActionType,
    AskLabel,
    CategoryType,
    FieldLabel,
    Hierarchy,
    ImageType,
    LatentType,
    Point2dType,
    SlotLabel,
    TextType,
    VectorType,
)

_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
_SLOT = re.compile(r"\{([A-Za-z_][A-Za-z0-9_]*)\}")

# Which label kinds each module type may carry (the type table of the language).
ALLOWED_LABELS: dict[str, tuple[str, ...]] = {
    "category": ("slot", "ask", "field"),
    "point2d": ("detect", "field"),
    "vector": ("field",),
    "action": ("action",),
    "latent": (),
}


def instruction_slots(instruction: str) -> list[str]:
    """The `{slot}` names of an instruction pattern, in order."""
    return _SLOT.findall(instruction)


@dataclass(frozen=True)
class HierarchyGraph:
    """A checked hierarchy with its dependency graph and the layer of every node."""

    hierarchy: Hierarchy
    graph: nx.DiGraph
    layers: dict[str, int]

    @property
    def depth(self) -> int:
        """Attention layers the network needs: the deepest module's layer."""
        return max((self.layers[m.name] for m in self.hierarchy.modules), default=0)

    def modules_at(self, layer: int) -> list[str]:
        """Modules whose own layer is `layer`, in file order."""
        return [m.name for m in self.hierarchy.modules if self.layers[m.name] == layer]


class _Checker:
    def __init__(self, hierarchy: Hierarchy, source_map: SourceMap | None) -> None:
        self.h = hierarchy
        self.map = source_map or SourceMap()
        self.found: list[Diagnostic] = []
        self.kinds: dict[str, str] = {}  # name -> "input:<type>" / "module:<type>"
        self.duplicates: set[tuple[str, int]] = set()  # ("module", index) defined a second time

    def report(
        self,
        code: str,
        message: str,
        key: tuple[object, ...],
        hint: str | None = None,
        severity: str = "error",
    ) -> None:
        span: Span | None = self.map.get(*key)
        self.found.append(Diagnostic(code, message, span, hint, severity))  # type: ignore[arg-type]

    # -- names --------------------------------------------------------------

    def check_name(self, name: str, key: tuple[object, ...], what: str) -> None:
        if name in KEYWORDS:
            self.report(
                "E103",
                f"`{name}` is a keyword and cannot be {what}",
                key,
                hint=f"rename it, e.g. `{name.capitalize()}`",
            )
        elif not _IDENTIFIER.match(name):
            self.report(
                "E001",
                f"`{name}` is not a valid name",
                key,
                hint="names are letters, digits and `_`, not starting with a digit",
            )

    def names(self) -> None:
        h = self.h
        self.check_name(h.name, ("name",), "the hierarchy's name")
        if h.parent is not None:
            self.check_name(h.parent, ("parent", "name"), "a parent name")
        first_seen: dict[str, tuple[object, ...]] = {}
        items = [("input", i, item) for i, item in enumerate(h.inputs)] + [
            ("module", i, item) for i, item in enumerate(h.modules)
        ]
        # Inputs and modules share one namespace; a later definition is the duplicate.
        items.sort(key=lambda entry: self._position(entry[0], entry[1]))
        for kind, index, item in items:
            key = (kind, index, "name")
            self.check_name(item.name, key, "an input or module name")
            if item.name in first_seen:
                first = self.map.get(*first_seen[item.name])
                where = f" on line {first.line}" if first else ""
                self.report(
                    "E101",
                    f"`{item.name}` is defined twice",
                    key,
                    hint=f"the first definition is{where}; rename one of them",
                )
                self.duplicates.add((kind, index))
            else:
                first_seen[item.name] = key
                self.kinds[item.name] = f"{kind}:{item.type.kind}"

    def _position(self, kind: str, index: int) -> tuple[int, int, int]:
        span = self.map.get(kind, index, "name")
        order = 0 if kind == "input" else 1
        if span is None:
            return (order, index, 0)
        return (span.line, span.column, 0)

    # -- types --------------------------------------------------------------

    def types(self) -> None:
        for index, item in enumerate(self.h.inputs):
            key = ("input", index, "type")
            input_type = item.type
            if isinstance(input_type, TextType) and input_type.tokens == 0:
                self.report(
                    "E205", "`text` needs at least one token", key, "write `tokens=N` with N > 0"
                )
            elif isinstance(input_type, ImageType):
                self.image(input_type, key)
            elif isinstance(input_type, VectorType) and input_type.size == 0:
                self.report(
                    "E205", "`vector(0)` has zero width", key, "write `vector(N)` with N > 0"
                )
        for index, module in enumerate(self.h.modules):
            key = ("module", index, "type")
            module_type = module.type
            if isinstance(module_type, CategoryType):
                if not module_type.classes:
                    self.report(
                        "E205",
                        "a category needs at least one class",
                        key,
                        "list the classes, e.g. `category(red, green)`",
                    )
                repeated = [c for c, n in Counter(module_type.classes).items() if n > 1]
                for name in repeated:
                    self.report(
                        "E205", f"class `{name}` is listed twice", key, "list each class once"
                    )
                for name in module_type.classes:
                    if name in KEYWORDS:
                        self.check_name(name, key, "a class")
                    elif not _IDENTIFIER.match(name):
                        self.report("E205", f"class `{name}` is not a name", key)
            elif isinstance(module_type, VectorType) and module_type.size == 0:
                self.report(
                    "E205", "`vector(0)` has zero width", key, "write `vector(N)` with N > 0"
                )
            elif isinstance(module_type, ActionType):
                if module_type.size == 0:
                    self.report(
                        "E205", "`action(0)` has zero width", key, "write `action(N)` with N > 0"
                    )
                if module_type.horizon == 0:
                    self.report(
                        "E205",
                        "an action horizon must be at least 1",
                        key,
                        "write `horizon=H` with H > 0, or leave it out for one step",
                    )

    def image(self, image: ImageType, key: tuple[object, ...]) -> None:
        if 0 in (image.height, image.width, image.patch):
            self.report("E205", "an image's size and patch must be positive", key)
            return
        if image.height % image.patch == 0 and image.width % image.patch == 0:
            return
        # Suggest the divisor of both sides nearest to what was written.
        common = math.gcd(image.height, image.width)
        small = [size for size in range(1, math.isqrt(common) + 1) if common % size == 0]
        fits = small + [common // size for size in small]
        closest = min(fits, key=lambda size: (abs(size - image.patch), size))
        self.report(
            "E205",
            f"patch {image.patch} does not divide the image size {image.height}x{image.width}",
            key,
            hint=f"use a patch that divides both, e.g. `patch={closest}`",
        )

    # -- references ---------------------------------------------------------

    def undefined(
        self, name: str, key: tuple[object, ...], what: str, candidates: list[str] | None = None
    ) -> None:
        pool = candidates if candidates is not None else list(self.kinds)
        hint = did_you_mean(name, pool) or (
            f"define it with `module {name} : ...` or `input {name} : ...`"
            if candidates is None
            else None
        )
        self.report("E102", f"{what} `{name}` is not defined", key, hint=hint)

    def sources_and_labels(self) -> None:
        slots = instruction_slots(self.h.instruction)
        for index, module in enumerate(self.h.modules):
            base = ("module", index)
            if not module.sources:
                self.report(
                    "E303",
                    f"module `{module.name}` has no sources",
                    (*base, "name"),
                    hint="add `<- SOURCE, ...`: the inputs or modules it attends to",
                )
            for position, source in enumerate(module.sources):
                key = (*base, "source", position)
                if source.name in KEYWORDS:
                    self.check_name(source.name, key, "a source")
                elif source.name not in self.kinds:
                    self.undefined(source.name, key, "source")
                elif source.focus == "label":
                    self.focus(module, index, position, source.name)
            self.label(module, index, slots)

    def focus(self, module, index: int, position: int, source: str) -> None:  # noqa: ANN001
        kind = self.kinds[source]
        key = ("module", index, "focus", position)
        if kind == "input:image":
            if not isinstance(module.type, Point2dType):
                self.report(
                    "E204",
                    f"`{source}@label` focuses on the patch of a `point2d` label, "
                    f"but `{module.name}` is a {module.type.kind} module",
                    key,
                    hint=f"drop `@label`, or make `{module.name}` a `point2d` module",
                )
            elif module.label is None:
                self.report(
                    "E204",
                    f"`{source}@label` needs `{module.name}` to have a label",
                    key,
                    hint="add a label such as `~ detect(Object)`, or drop `@label`",
                )
        elif kind == "input:text":
            if not isinstance(module.type, CategoryType):
                self.report(
                    "E204",
                    f"`{source}@label` focuses on the tokens of a `category` label, "
                    f"but `{module.name}` is a {module.type.kind} module",
                    key,
                    hint=f"drop `@label`, or make `{module.name}` a `category` module",
                )
            elif module.label is None:
                self.report(
                    "E204",
                    f"`{source}@label` needs `{module.name}` to have a label",
                    key,
                    hint="add a label such as `~ slot(object)`, or drop `@label`",
                )
        else:
            self.report(
                "E204",
                f"`{source}` is a {kind.replace(':', ' of type ')}; `@label` works only on "
                "an image or text input",
                key,
                hint="drop `@label`",
            )

    def label(self, module, index: int, slots: list[str]) -> None:  # noqa: ANN001
        label = module.label
        if label is None:
            return
        key = ("module", index, "label")
        allowed = ALLOWED_LABELS[module.type.kind]
        if label.kind not in allowed:
            if isinstance(module.type, LatentType):
                hint = "a `latent` module has no head; drop the label"
            else:
                kinds = [f"`{k}`" for k in allowed]
                listed = kinds[0] if len(kinds) == 1 else ", ".join(kinds[:-1]) + " or " + kinds[-1]
                hint = f"use {listed} for a {module.type.kind}"
            self.report(
                "E201",
                f"{'an' if label.kind[0] in 'aeiou' else 'a'} `{label.kind}` label does not fit "
                f"the {module.type.kind} module "
                f"`{module.name}`",
                key,
                hint=hint,
            )
            return
        if isinstance(label, SlotLabel) and (
            label.slot in KEYWORDS or not _IDENTIFIER.match(label.slot)
        ):
            self.check_name(label.slot, (*key, "argument"), "a slot name")
        elif label.kind == "slot" and label.slot not in slots:
            hint = did_you_mean(label.slot, slots) or (
                "the instruction names " + ", ".join(f"`{{{s}}}`" for s in slots)
                if slots
                else "put `{" + label.slot + "}` into the instruction"
            )
            self.report(
                "E202",
                f"`slot({label.slot})` names no `{{{label.slot}}}` in the instruction",
                (*key, "argument"),
                hint=hint,
            )
        if label.kind == "detect":
            target = label.module
            if target not in self.kinds:
                modules = [m.name for m in self.h.modules]
                self.undefined(target, (*key, "argument"), "label argument", modules)
            elif self.kinds[target] != "module:category":
                categories = [m.name for m in self.h.modules if isinstance(m.type, CategoryType)]
                hint = did_you_mean(target, categories) or (
                    "the category modules are " + ", ".join(f"`{c}`" for c in categories)
                    if categories
                    else "add a category module that names the object"
                )
                self.report(
                    "E203",
                    f"`detect({target})`: `{target}` is not a category module",
                    (*key, "argument"),
                    hint=hint,
                )

    # -- graph ----------------------------------------------------------------

    def graph(self) -> nx.DiGraph:
        graph = nx.DiGraph()
        for item in self.h.inputs:
            graph.add_node(item.name, kind="input")
        for module in self.h.modules:
            graph.add_node(module.name, kind="module")
        for index, module in enumerate(self.h.modules):
            # A second definition of a name is already E101; its edges would only add
            # cycles and layers that belong to neither definition.
            if ("module", index) in self.duplicates:
                continue
            for source in module.sources:
                if source.name in self.kinds:
                    graph.add_edge(source.name, module.name)
        return graph

    def cycles(self, graph: nx.DiGraph) -> bool:
        index_of = {m.name: i for i, m in enumerate(self.h.modules)}
        found = False
        components = [
            component
            for component in nx.strongly_connected_components(graph)
            if len(component) > 1 or graph.has_edge(*(2 * tuple(component)))
        ]
        for component in components:
            found = True
            start = min(component, key=lambda name: index_of.get(name, -1))
            edges = nx.find_cycle(graph.subgraph(component), source=start)
            on_cycle = [edge[0] for edge in edges]
            # Read the cycle from its first module in the file; the caret goes on the
            # source of that module that closes the cycle.
            first = min(on_cycle, key=lambda name: index_of[name])
            turn = on_cycle.index(first)
            path = on_cycle[turn:] + on_cycle[:turn] + [first]
            closing_source = path[-2]
            module = self.h.modules[index_of[first]]
            position = module.source_names.index(closing_source)
            self.report(
                "E301",
                "the sources form a cycle: " + " -> ".join(f"`{p}`" for p in path),
                ("module", index_of[first], "source", position),
                hint="a module may only attend to inputs and modules that do not depend on it",
            )
        return found

    def output(self) -> None:
        output = self.h.output
        if output is None:
            actions = [m.name for m in self.h.modules if isinstance(m.type, ActionType)]
            hint = (
                f"add `output {actions[0]}`"
                if actions
                else "add an `action(N)` module and `output` it"
            )
            self.report("E302", "the hierarchy has no `output`", ("name",), hint=hint)
            return
        if output not in self.kinds:
            modules = [m.name for m in self.h.modules]
            self.undefined(output, ("output", "name"), "output", modules)
            return
        kind = self.kinds[output]
        if kind != "module:action":
            actions = [m.name for m in self.h.modules if isinstance(m.type, ActionType)]
            hint = (
                f"output `{actions[0]}` instead"
                if actions
                else f"make `{output}` an `action(N)` module"
            )
            what = "an input" if kind.startswith("input") else f"a {kind.split(':')[1]} module"
            self.report(
                "E302",
                f"the output `{output}` is {what}, not an `action` module",
                ("output", "name"),
                hint=hint,
            )

    def reuse(self) -> None:
        reuse = self.h.reuse
        if reuse is None:
            return
        if reuse.parent != self.h.parent:
            hint = (
                f"write `reuse from {self.h.parent}`"
                if self.h.parent
                else f"add `parent {reuse.parent}`"
            )
            self.report(
                "E401",
                f"`reuse from {reuse.parent}` while the parent is "
                + (f"`{self.h.parent}`" if self.h.parent else "not set"),
                ("reuse", "name"),
                hint=hint,
            )
        starts_from: dict[str, str] = {}  # child name -> the parent name it starts from
        for position, rule in enumerate(reuse.rules):
            if rule.old == "*":
                continue
            old_key = ("rule", position, "old")
            if rule.old in KEYWORDS or not _IDENTIFIER.match(rule.old):
                self.check_name(rule.old, old_key, "a reuse name")
                continue
            target_key = ("rule", position, "new") if rule.new is not None else old_key
            if rule.target in KEYWORDS or not _IDENTIFIER.match(rule.target):
                self.check_name(rule.target, target_key, "a reuse name")
                continue
            if rule.target not in self.kinds:
                self.undefined(rule.target, target_key, "reuse name", list(self.kinds))
                continue
            earlier = starts_from.setdefault(rule.target, rule.old)
            if earlier != rule.old:
                self.report(
                    "E402",
                    f"reuse maps both `{earlier}` and `{rule.old}` to `{rule.target}`",
                    target_key,
                    hint="one child module can start from one parent module; drop a rule",
                )

    def warnings(self, graph: nx.DiGraph) -> None:
        for index, item in enumerate(self.h.inputs):
            if item.name in graph and graph.out_degree(item.name) == 0:
                self.report(
                    "W101",
                    f"no module attends to the input `{item.name}`",
                    ("input", index, "name"),
                    hint="add it to a module's sources, or remove it",
                    severity="warning",
                )
        for index, module in enumerate(self.h.modules):
            if module.name == self.h.output or module.name not in graph:
                continue
            if graph.out_degree(module.name) == 0:
                self.report(
                    "W102",
                    f"module `{module.name}` feeds nothing and is not the output "
                    "(an auxiliary head)",
                    ("module", index, "name"),
                    hint="add it to another module's sources if the action should use it",
                    severity="warning",
                )

    def strings(self) -> None:
        # Strings are one line; a line break (from JSON, or from code) could not be written back.
        h = self.h
        found: list[tuple[str, tuple[object, ...], str]] = [
            (h.instruction, ("instruction",), "the instruction")
        ]
        for index, item in enumerate(h.inputs):
            if item.doc is not None:
                found.append(
                    (item.doc, ("input", index, "doc"), f"the doc string of `{item.name}`")
                )
        for index, module in enumerate(h.modules):
            if module.doc is not None:
                found.append(
                    (module.doc, ("module", index, "doc"), f"the doc string of `{module.name}`")
                )
            label_key = ("module", index, "label", "argument")
            if isinstance(module.label, AskLabel):
                found.append((module.label.question, label_key, f"the question of `{module.name}`"))
            elif isinstance(module.label, FieldLabel):
                found.append((module.label.key, label_key, f"the field key of `{module.name}`"))
        for text, key, what in found:
            if "\n" in text or "\r" in text:
                self.report(
                    "E001",
                    f"{what} has a line break",
                    key,
                    hint="strings are one line; write the line breaks as spaces",
                )

    def run(self) -> tuple[list[Diagnostic], nx.DiGraph]:
        self.names()
        self.strings()
        self.types()
        self.sources_and_labels()
        graph = self.graph()
        has_cycle = self.cycles(graph)
        self.output()
        self.reuse()
        if not has_cycle:
            self.warnings(graph)
        return sorted(self.found, key=sort_key), graph


def check(hierarchy: Hierarchy, source_map: SourceMap | None = None) -> list[Diagnostic]:
    """Every diagnostic of the language's section 4 for a typed hierarchy, in source order."""
    diagnostics, _ = _Checker(hierarchy, source_map).run()
    return diagnostics


def layers_of(hierarchy: Hierarchy, graph: nx.DiGraph) -> dict[str, int]:
    """Inputs are layer 0; a module is one more than the deepest of its sources."""
    layers: dict[str, int] = {item.name: 0 for item in hierarchy.inputs}
    for name in nx.topological_sort(graph):
        predecessors = list(graph.predecessors(name))
        if name not in layers:
            layers[name] = 1 + max((layers[p] for p in predecessors), default=0)
    return layers


def analyse(hierarchy: Hierarchy, source_map: SourceMap | None = None) -> HierarchyGraph:
    """Check a hierarchy and return its graph with layers; raise HierError if it is invalid."""
    diagnostics, graph = _Checker(hierarchy, source_map).run()
    if any(d.severity == "error" for d in diagnostics):
        raise HierError(diagnostics)
    return HierarchyGraph(hierarchy, graph, layers_of(hierarchy, graph))
