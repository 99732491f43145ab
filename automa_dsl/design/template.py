"""The offline `template` backend: decompose the library's instruction families by rule.

It plays the LLM for the tasks of the paper, without a model. An instruction is
matched against one family's phrasing; its words fill the family's slots; the
inputs, the end-effector field and the action width are taken from the
reference hierarchy, since an instruction cannot tell them.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Literal

from automa_dsl.design.backends import Answer
from automa_dsl.design.errors import DesignError
from automa_dsl.design.prompt import DesignRequest, Message
from automa_dsl.model import (
    ActionLabel,
    ActionType,
    CategoryType,
    DetectLabel,
    FieldLabel,
    Hierarchy,
    ImageType,
    Input,
    Module,
    Point2dType,
    SlotLabel,
    Source,
    TextType,
    VectorType,
)

BLOCK_COLOURS = ("red", "green", "blue", "yellow")
SORT_OBJECTS = ("milk", "bread", "cereal", "can")
TABLETOP_OBJECTS = ("fanta", "coke", "sprite", "water", "juice")
TABLETOP_TASKS = ("pick", "push", "rotate")

_WORD = r"[a-z][a-z0-9_]*"
_SCENE = re.compile(
    r"(?:\s*,\s*|\s+)(?:with|among)\s+(?P<scene>[^,]*\b(?:distractors?|other|others|clutter)\b.*)$"
)


@dataclass(frozen=True)
class Family:
    """One instruction family of the library and how its hierarchy is built."""

    name: str
    phrasing: re.Pattern[str]
    pattern: str
    objects: tuple[str, ...]
    # Objects that differ from demo to demo even without distractors (e.g. sort's four items).
    varied: bool = False
    # Scenes that always hold distractors, so the name takes no `_dist`.
    cluttered: bool = False
    tasks: tuple[str, ...] = ()
    # The goal follows from what the object is (its bin), so the controller reads it.
    control_reads_object: bool = False


FAMILIES = (
    Family(
        "lift",
        re.compile(rf"lift the (?P<object>{_WORD}) block"),
        "lift the {object} block",
        BLOCK_COLOURS,
    ),
    Family(
        "stack",
        re.compile(
            rf"(?P<task>stack) the (?P<top>{_WORD}) block on (?:top of )?the "
            rf"(?P<bottom>{_WORD}) block"
        ),
        "{task} the {top} block on the {bottom} block",
        BLOCK_COLOURS,
        tasks=("stack",),
    ),
    Family(
        "sort",
        re.compile(rf"put the (?P<object>{_WORD}) in its bin"),
        "put the {object} in its bin",
        SORT_OBJECTS,
        varied=True,
        control_reads_object=True,
    ),
    Family(
        "tabletop",
        re.compile(rf"(?P<task>{'|'.join(TABLETOP_TASKS)})(?: up)? the (?P<object>{_WORD})"),
        "{task} the {object}",
        TABLETOP_OBJECTS,
        varied=True,
        cluttered=True,
        tasks=TABLETOP_TASKS,
    ),
)

_KNOWN = (
    '"lift the {object} block", "stack the {top} block on the {bottom} block", '
    '"put the {object} in its bin" and "pick|push|rotate the {object}", each optionally '
    'followed by ", with distractors"'
)


class TemplateMiss(DesignError):
    """The instruction is not one the template backend knows how to decompose."""


@dataclass(frozen=True)
class Embodiment:
    """What an instruction cannot tell: observation inputs, the arm's field, the action."""

    text: Input
    image: Input
    state: Input | None
    arm: Module | None
    control_name: str
    control_type: ActionType

    @classmethod
    def default(cls) -> Embodiment:
        """The library's setup: 16 language tokens, a 128-px camera, a 7-D end-effector pose."""
        state = Input(name="EE", type=VectorType(size=7))
        return cls(
            Input(name="Lang", type=TextType(tokens=16)),
            Input(name="Image", type=ImageType(height=128, width=128, patch=16)),
            state,
            _arm("Arm", state, "robot0_eef_pose"),
            "CTRL",
            ActionType(size=7),
        )

    @classmethod
    def of(cls, reference: Hierarchy | None) -> Embodiment:
        """The setup of a reference hierarchy, falling back to the library's for what it lacks."""
        default = cls.default()
        if reference is None:
            return default
        inputs = [item.model_copy(update={"doc": None}) for item in reference.inputs]
        text = next((i for i in inputs if isinstance(i.type, TextType)), default.text)
        image = next((i for i in inputs if isinstance(i.type, ImageType)), default.image)
        # A reference without a state input (like h2) designs a hierarchy without one.
        state = next((i for i in inputs if isinstance(i.type, VectorType)), None)
        arm = None
        if state is not None:
            key, name = "robot0_eef_pose", "Arm"
            for module in reference.modules:
                if (
                    isinstance(module.type, VectorType)
                    and isinstance(module.label, FieldLabel)
                    and module.source_names == (state.name,)
                ):
                    key, name = module.label.key, module.name
                    break
            arm = _arm(name, state, key)
        control = reference.module(reference.output) if reference.output else None
        if control is None or not isinstance(control.type, ActionType):
            return cls(text, image, state, arm, default.control_name, default.control_type)
        return cls(text, image, state, arm, control.name, control.type)


def _arm(name: str, state: Input, key: str) -> Module:
    width = state.type.size if isinstance(state.type, VectorType) else 7
    return Module(
        name=name,
        type=VectorType(size=width),
        sources=(Source(name=state.name),),
        label=FieldLabel(key=key),
    )


def _normalise(instruction: str) -> str:
    return " ".join(instruction.strip().rstrip(".!").lower().split())


def _classes(vocabulary: tuple[str, ...], named: list[str]) -> tuple[str, ...]:
    return vocabulary + tuple(value for value in dict.fromkeys(named) if value not in vocabulary)


def _module_name(slot: str) -> str:
    return slot[:1].upper() + slot[1:]


def decompose(instruction: str, reference: Hierarchy | None = None) -> Hierarchy:
    """The hierarchy for an instruction of a known family; raise TemplateMiss for others."""
    command = _normalise(instruction)
    scene = _SCENE.search(command)
    distractors = scene is not None
    if scene is not None:
        command = command[: scene.start()]
    for family in FAMILIES:
        match = family.phrasing.fullmatch(command)
        if match is not None:
            return _build(family, match, distractors, Embodiment.of(reference))
    raise TemplateMiss(
        f'the template backend cannot decompose "{instruction.strip()}": it knows {_KNOWN}; '
        "use --backend openai for other tasks"
    )


def _build(family: Family, match: re.Match[str], distractors: bool, setup: Embodiment) -> Hierarchy:
    values = match.groupdict()
    object_slots = [slot for slot in values if slot != "task"]
    named = [values[slot] for slot in object_slots]
    if len(set(named)) < len(named):
        raise TemplateMiss(
            f"the instruction names `{named[0]}` for two different objects; name two objects"
        )
    # Without distractors a block scene holds exactly the named blocks; otherwise the module
    # must tell the named object from the family's others, so it learns all of them.
    varied = family.varied or distractors
    lang, image = setup.text.name, setup.image.name
    modules: list[Module] = []
    if family.tasks:
        tasks = _classes(family.tasks, [values["task"]])
        # One task means a constant label: there is no word to focus on.
        focus: Literal["label"] | None = "label" if len(tasks) > 1 else None
        modules.append(
            Module(
                name="Task",
                type=CategoryType(classes=tasks),
                sources=(Source(name=lang, focus=focus),),
                label=SlotLabel(slot="task"),
            )
        )
    localisers: list[Module] = []
    for slot in object_slots:
        classes = _classes(family.objects, [values[slot]]) if varied else (values[slot],)
        name = _module_name(slot)
        modules.append(
            Module(
                name=name,
                type=CategoryType(classes=classes),
                sources=(Source(name=lang, focus="label"),),
                label=SlotLabel(slot=slot),
            )
        )
        # A fixed object gets a localiser named for it (Fig. 9's RedLoc); a varied one is
        # named for its role, since it must find whichever object the instruction names.
        where = _module_name(values[slot]) if len(classes) == 1 else _module_name(slot[:3])
        localisers.append(
            Module(
                name=f"{where}Loc",
                type=Point2dType(),
                sources=(Source(name=image, focus="label"), Source(name=name)),
                label=DetectLabel(module=name),
            )
        )
    modules.extend(localisers)
    control_sources = []
    if family.tasks:
        control_sources.append(Source(name="Task"))
    if family.control_reads_object:
        control_sources.extend(Source(name=_module_name(slot)) for slot in object_slots)
    control_sources.extend(Source(name=m.name) for m in localisers)
    if setup.arm is not None:
        modules.append(setup.arm)
        control_sources.append(Source(name=setup.arm.name))
    modules.append(
        Module(
            name=setup.control_name,
            type=setup.control_type,
            sources=tuple(control_sources),
            label=ActionLabel(),
        )
    )
    inputs = tuple(item for item in (setup.text, setup.image, setup.state) if item is not None)
    suffix = "_dist" if distractors and not family.cluttered else ""
    return Hierarchy(
        name=family.name + suffix,
        instruction=family.pattern,
        inputs=inputs,
        modules=tuple(modules),
        output=setup.control_name,
    )


class TemplateBackend:
    """Answers with the decomposed hierarchy as `.hier` text; it needs no model."""

    name = "template"
    model: str | None = None

    def __init__(self, request: DesignRequest) -> None:
        self.request = request

    def complete(self, messages: list[Message]) -> Answer:
        """The same rule-built answer every round (it checks the first time)."""
        hierarchy = decompose(self.request.instruction, self.request.example)
        said = self.request.instruction.strip().replace("\n", " ")
        header = f'# Designed by the template backend from "{said}".\n'
        return Answer(header + hierarchy.canonical_text(), "stop")
