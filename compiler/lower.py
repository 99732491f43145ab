"""Checked hierarchy -> plan: token layout, per-layer masks, heads and attention targets."""

from __future__ import annotations

import hashlib
from collections import defaultdict
from collections.abc import Mapping

from automa_dsl.checker import HierarchyGraph, analyse
from automa_dsl.formatter import format_label
from automa_dsl.model import (
    ActionType,
    CategoryType,
    Hierarchy,
    ImageType,
    Module,
    Point2dType,
    VectorType,
)
from compiler.plan import (
    DEFAULT_LOSS,
    MASK_MODES,
    FocusPlan,
    HeadPlan,
    HeadType,
    InputPlan,
    LayerPlan,
    LossPlan,
    MaskMode,
    ModulePlan,
    Plan,
    TargetPlan,
    TokenBlock,
    point_image,
)


class LoweringError(ValueError):
    """The hierarchy or the options cannot be lowered (a one-line reason with a fix)."""


def lower(hierarchy: Hierarchy | HierarchyGraph, mask_mode: MaskMode = "hard") -> Plan:
    """Compile a hierarchy (or its checked graph from `automa_dsl.analyse`) into a plan."""
    if mask_mode not in MASK_MODES:
        raise LoweringError(f"unknown mask mode `{mask_mode}`; use one of {', '.join(MASK_MODES)}")
    checked = hierarchy if isinstance(hierarchy, HierarchyGraph) else analyse(hierarchy)
    h = checked.hierarchy
    if not h.modules:
        raise LoweringError(f"hierarchy `{h.name}` has no modules; add at least an action module")
    assert h.output is not None  # the checker rejects a hierarchy without one

    blocks: dict[str, TokenBlock] = {}
    start = 0
    for item in h.inputs:
        blocks[item.name] = TokenBlock(
            name=item.name, kind="input", start=start, count=item.type.token_count
        )
        start += item.type.token_count
    for module in h.modules:
        blocks[module.name] = TokenBlock(name=module.name, kind="module", start=start, count=1)
        start += 1
    width = start
    input_kinds = {item.name: item.type.kind for item in h.inputs}
    module_names = {module.name for module in h.modules}

    layer_of = {module.name: checked.layers[module.name] for module in h.modules}
    by_layer: dict[int, list[str]] = defaultdict(list)
    for module in h.modules:
        by_layer[layer_of[module.name]].append(module.name)
    depth = checked.depth

    # What each module may read at its own layer: exactly its sources' tokens.
    source_runs = {
        module.name: _merge(blocks, _unique(module.source_names)) for module in h.modules
    }

    layers = []
    everything = ((0, width),)
    for index in range(1, depth + 1):
        if mask_mode == "hard":
            rows = tuple(
                source_runs[module.name]
                if layer_of[module.name] == index
                # A slot that is not computed here only sees itself: it carries its value.
                else ((blocks[module.name].start, 1),)
                for module in h.modules
            )
        else:
            rows = tuple(everything for _ in h.modules)
        layers.append(
            LayerPlan(index=index, active=tuple(by_layer[index]), allowed=rows, width=width)
        )

    modules = tuple(
        ModulePlan(
            name=module.name,
            type=module.type,
            layer=layer_of[module.name],
            slot=blocks[module.name].start,
            sources=tuple(_unique(module.source_names)),
            module_sources=tuple(n for n in _unique(module.source_names) if n in module_names),
            output=module.name == h.output,
        )
        for module in h.modules
    )
    heads = tuple(head for module in h.modules if (head := _head(h, module)) is not None)
    targets = tuple(
        _target(module, layer_of, blocks, input_kinds, source_runs) for module in h.modules
    )
    text = h.canonical_text()
    return Plan(
        hierarchy=h.name,
        version=h.version,
        hash=hashlib.sha256(text.encode("utf-8")).hexdigest(),
        mask_mode=mask_mode,
        depth=depth,
        tokens=tuple(blocks.values()),
        inputs=tuple(
            InputPlan(
                name=item.name,
                type=item.type,
                start=blocks[item.name].start,
                count=blocks[item.name].count,
            )
            for item in h.inputs
        ),
        modules=modules,
        layers=tuple(layers),
        heads=heads,
        targets=targets,
        losses=LossPlan(hierarchy=mask_mode != "none"),
        output=h.output,
        instruction=h.instruction,
        canonical_text=text,
    )


def _target(
    module: Module,
    layer_of: Mapping[str, int],
    blocks: Mapping[str, TokenBlock],
    input_kinds: Mapping[str, str],
    source_runs: Mapping[str, tuple[tuple[int, int], ...]],
) -> TargetPlan:
    """Eq. 1's target: the allowed keys, narrowed to the focused sources where there are any.

    A focus names where the module must look (the labelled patch, the label's tokens);
    the other sources stay readable but are not what the attention is pulled onto.
    """
    focus = tuple(
        FocusPlan(
            source=source.name,
            kind="patch" if input_kinds[source.name] == "image" else "tokens",
            start=blocks[source.name].start,
            count=blocks[source.name].count,
        )
        for source in module.sources
        if source.focus == "label" and source.name in input_kinds
    )
    runs = (
        tuple((f.start, f.count) for f in sorted(focus, key=lambda f: f.start))
        if focus
        else source_runs[module.name]
    )
    return TargetPlan(
        module=module.name,
        layer=layer_of[module.name],
        keys=tuple(index for start, count in runs for index in range(start, start + count)),
        focus=focus,
    )


def _unique(names: tuple[str, ...]) -> list[str]:
    return list(dict.fromkeys(names))


def _merge(blocks: dict[str, TokenBlock], names: list[str]) -> tuple[tuple[int, int], ...]:
    """Token runs of the named blocks, sorted and with touching runs joined."""
    runs: list[list[int]] = []
    for start, count in sorted((blocks[n].start, blocks[n].count) for n in names):
        if runs and runs[-1][0] + runs[-1][1] == start:
            runs[-1][1] += count
        else:
            runs.append([start, count])
    return tuple((start, count) for start, count in runs)


def _head(h: Hierarchy, module: Module) -> HeadPlan | None:
    module_type = module.type
    head_type: HeadType
    classes: tuple[str, ...] = ()
    horizon = 1
    scale = image = None
    if isinstance(module_type, CategoryType):
        head_type, dim, classes = "category", len(module_type.classes), module_type.classes
    elif isinstance(module_type, Point2dType):
        head_type, dim = "point2d", 2
        image, scale = _point_image(h, module)
    elif isinstance(module_type, VectorType):
        head_type, dim = "vector", module_type.size
    elif isinstance(module_type, ActionType):
        head_type, dim = "action", module_type.size * module_type.horizon
        horizon = module_type.horizon
    else:
        return None  # latent: attention only
    return HeadPlan(
        module=module.name,
        type=head_type,
        dim=dim,
        loss=DEFAULT_LOSS[head_type],
        label=format_label(module.label) if module.label is not None else None,
        supervision=module.label,
        classes=classes,
        horizon=horizon,
        scale=scale,
        image=image,
        output=module.name == h.output,
    )


def _point_image(h: Hierarchy, module: Module) -> tuple[str | None, tuple[int, int] | None]:
    """The image a point2d module's pixels are in, and its (width, height)."""
    images = [item.name for item in h.inputs if isinstance(item.type, ImageType)]
    name = point_image(module.source_names, images)
    if name is None:
        return None, None
    image = h.input(name)
    assert image is not None and isinstance(image.type, ImageType)
    return name, (image.type.width, image.type.height)
