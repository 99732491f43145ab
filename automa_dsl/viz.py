"""Pictures of hierarchies: the graph with graphviz, the diff of two, and the attention masks.

The graph puts inputs at the bottom and each module on the rank of its layer,
with an edge from every source; a diff colours what changed as in Fig. 9 of the
paper (added red, removed grey and dashed, changed orange). Mask grids are drawn
from a compiled plan, never recomputed here.
"""

from __future__ import annotations

import html
import io
from collections.abc import Callable, Iterable
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any, Literal

import graphviz

from automa_dsl.checker import analyse
from automa_dsl.formatter import format_label, format_type
from automa_dsl.model import Hierarchy, Input, Module
from automa_dsl.semantic_diff import all_items, diff, find_renames

if TYPE_CHECKING:
    from PIL import Image as PILImage

    from compiler.plan import Plan

Status = Literal["same", "added", "removed", "changed"]
FORMATS = ("svg", "png", "dot")
INSTALL_DOT = (
    "the `dot` program of graphviz is not installed; install it with "
    "`apt-get install graphviz` (setup.sh does this) and retry"
)

# Fig. 9: red marks what is new. Removed is grey, changed orange.
COLORS: dict[Status, str] = {
    "same": "black",
    "added": "red",
    "removed": "grey",
    "changed": "orange",
}
FILLS: dict[Status, str] = {
    "same": "white",
    "added": "#fde2de",
    "removed": "#f2f2f2",
    "changed": "#ffedd2",
}
INPUT_FILL = "#e8eef8"
FONT = "Helvetica"


class DotMissing(Exception):
    """graphviz's `dot` is not installed."""


class RenderError(Exception):
    """`dot` ran but failed."""


@dataclass(frozen=True)
class _Node:
    id: str
    name: str
    kind: Literal["input", "module"]
    layer: int
    type_text: str
    label_text: str | None
    status: Status = "same"
    note: str | None = None
    output: bool = False


@dataclass(frozen=True)
class _Edge:
    tail: str
    head: str
    focus: bool
    status: Status = "same"


def _node(item: Input | Module, node_id: str, layer: int, output: str | None) -> _Node:
    label = None
    if isinstance(item, Module) and item.label is not None:
        label = "~ " + format_label(item.label)
    kind: Literal["input", "module"] = "input" if isinstance(item, Input) else "module"
    return _Node(
        node_id, item.name, kind, layer, format_type(item.type), label, output=item.name == output
    )


def _html_label(node: _Node) -> str:
    color = COLORS[node.status] if node.status != "same" else "#444444"
    parts = [f"<b>{html.escape(node.name)}</b>"]
    parts.append(f'<font point-size="10">{html.escape(node.type_text)}</font>')
    if node.label_text:
        parts.append(f'<font point-size="10">{html.escape(node.label_text)}</font>')
    if node.note:
        parts.append(f'<font point-size="9" color="{color}"><i>{html.escape(node.note)}</i></font>')
    return "<" + "<br/>".join(parts) + ">"


def _graph(title: str) -> graphviz.Digraph:
    graph = graphviz.Digraph(
        "hierarchy",
        graph_attr={
            "rankdir": "BT",
            "label": title,
            "labelloc": "t",
            "fontname": FONT,
            "fontsize": "16",
            "nodesep": "0.3",
            "ranksep": "0.45",
            "bgcolor": "white",
        },
        node_attr={"fontname": FONT, "fontsize": "12", "shape": "box", "margin": "0.12,0.06"},
        edge_attr={"fontname": FONT, "fontsize": "9", "arrowsize": "0.7"},
    )
    return graph


def _draw(graph: graphviz.Digraph, nodes: Iterable[_Node], edges: Iterable[_Edge]) -> None:
    by_layer: dict[int, list[_Node]] = {}
    for node in nodes:
        by_layer.setdefault(node.layer, []).append(node)
    for layer in sorted(by_layer):
        # One rank per layer: the picture reads bottom-up as the network computes.
        with graph.subgraph(name=f"layer{layer}") as rank:
            rank.attr(rank="min" if layer == 0 else "same")
            for node in by_layer[layer]:
                styles = ["rounded", "filled"] if node.kind == "input" else ["filled"]
                if node.status == "removed":
                    styles.append("dashed")
                fill = INPUT_FILL if node.kind == "input" and node.status == "same" else None
                rank.node(
                    node.id,
                    label=_html_label(node),
                    style=",".join(styles),
                    color=COLORS[node.status],
                    fillcolor=fill or FILLS[node.status],
                    fontcolor="grey40" if node.status == "removed" else "black",
                    penwidth="1" if node.status == "same" else "2",
                    peripheries="2" if node.output else "1",
                    tooltip=f"{node.kind} {node.name} (layer {node.layer})",
                )
    for edge in edges:
        attributes = {"color": COLORS[edge.status]}
        if edge.status == "removed":
            attributes["style"] = "dashed"
        if edge.status in ("added", "removed", "changed"):
            attributes["penwidth"] = "1.6"
        if edge.focus:
            attributes["label"] = "@label"
            attributes["fontcolor"] = COLORS[edge.status] if edge.status != "same" else "grey30"
        graph.edge(edge.tail, edge.head, **attributes)


def _node_id(name: str) -> str:
    return f"n_{name}"


def hierarchy_graph(hierarchy: Hierarchy) -> graphviz.Digraph:
    """The hierarchy as a graph: inputs, modules ranked by layer, an edge per source."""
    layers = analyse(hierarchy).layers
    graph = _graph(f"{hierarchy.name} (version {hierarchy.version})")
    nodes = [
        _node(item, _node_id(item.name), layers[item.name], hierarchy.output)
        for item in all_items(hierarchy)
    ]
    edges = [
        _Edge(_node_id(source.name), _node_id(module.name), source.focus is not None)
        for module in hierarchy.modules
        for source in module.sources
    ]
    _draw(graph, nodes, edges)
    return graph


def diff_graph(a: Hierarchy, b: Hierarchy) -> graphviz.Digraph:
    """B drawn with what changed from A: added red, removed grey and dashed, changed orange."""
    a_layers, b_layers = analyse(a).layers, analyse(b).layers
    renames = find_renames(a, b)
    changes = diff(a, b)
    removed = {c.name for c in changes if c.op == "removed" and c.what in ("input", "module")}
    added = {c.name for c in changes if c.op == "added" and c.what in ("input", "module")}
    changed: dict[str, list[str]] = {}
    for change in changes:
        if change.what in ("type", "source", "label") or (
            change.what in ("input", "module") and change.op in ("changed", "renamed")
        ):
            changed.setdefault(change.name, []).append(_note(change.what, change.op, change.old))

    def removed_id(name: str) -> str:
        return f"x_{name}"

    nodes: list[_Node] = []
    for item in all_items(b):
        node = _node(item, _node_id(item.name), b_layers[item.name], b.output)
        if item.name in added:
            node = _replace(node, status="added")
        elif item.name in changed:
            node = _replace(node, status="changed", note="; ".join(changed[item.name]))
        nodes.append(node)
    for item in all_items(a):
        if item.name in removed and item.name not in renames:
            node = _node(item, removed_id(item.name), a_layers[item.name], None)
            nodes.append(_replace(node, status="removed"))

    def a_end(name: str) -> str:
        if name in removed:
            return removed_id(name)
        return _node_id(renames.get(name, name))

    a_edges = {
        (a_end(s.name), a_end(m.name)): s.focus is not None for m in a.modules for s in m.sources
    }
    b_edges = {
        (_node_id(s.name), _node_id(m.name)): s.focus is not None
        for m in b.modules
        for s in m.sources
    }
    edges: list[_Edge] = []
    for key, focus in b_edges.items():
        if key not in a_edges:
            edges.append(_Edge(*key, focus, "added"))
        elif a_edges[key] != focus:
            edges.append(_Edge(*key, focus, "changed"))
        else:
            edges.append(_Edge(*key, focus))
    for key, focus in a_edges.items():
        if key not in b_edges:
            edges.append(_Edge(*key, focus, "removed"))
    title = f"{a.name} (version {a.version}) \u2192 {b.name} (version {b.version})"
    graph = _graph(title)
    _draw(graph, nodes, edges)
    _legend(graph)
    return graph


def _replace(node: _Node, **changes: object) -> _Node:
    return replace(node, **changes)  # type: ignore[arg-type]


def _note(what: str, op: str, old: object) -> str:
    if op == "renamed":
        return f"was {old}"
    if what in ("input", "module"):
        return "doc changed"
    if what == "source":
        return f"{op} source"
    if old is None:
        return f"{what} added"
    return f"was {old}" if what in ("type", "label") else f"{what} changed"


def _legend(graph: graphviz.Digraph) -> None:
    rows = "".join(
        f'<tr><td bgcolor="{FILLS[status]}"><font color="{COLORS[status]}">'
        f"<b>{status}</b></font></td></tr>"
        for status in ("added", "removed", "changed")
    )
    graph.node(
        "legend",
        label=f'<<table border="0" cellborder="1" cellspacing="0" cellpadding="3">{rows}</table>>',
        shape="plaintext",
    )


# --- rendering ---------------------------------------------------------------------


def render(graph: graphviz.Digraph, fmt: str) -> bytes:
    """The graph as SVG or PNG bytes (through `dot`), or its DOT source."""
    if fmt == "dot":
        return graph.source.encode("utf-8")
    if fmt not in FORMATS:
        raise ValueError(f"unknown format {fmt}")
    try:
        return graph.pipe(format=fmt)
    except graphviz.ExecutableNotFound:
        raise DotMissing(INSTALL_DOT) from None
    except graphviz.CalledProcessError as error:
        message = (error.stderr or b"").decode("utf-8", "replace").strip().splitlines()
        raise RenderError(message[-1] if message else "dot failed") from None


# --- attention masks -----------------------------------------------------------------

_MASK_ON = "#2563eb"  # an active module may attend to this token
_MASK_CARRY = "#9a9a9a"  # a slot that only carries its own value forward
_GRID = "#e1e1e1"
_INK = "#1e1e1e"
_ROW = 16  # pixels per mask row
_GAP = 22  # between layer panels


@dataclass(frozen=True)
class _Column:
    """A token block's header: where it starts, how wide it is, and its label."""

    x: int
    width: int
    name: str
    upright: bool  # written across when it fits, else turned up the column


@dataclass(frozen=True)
class _MaskGeometry:
    """Where everything of the mask picture goes, shared by the PNG and the SVG."""

    column: int
    label_width: int
    header: int
    panel: int
    width: int
    height: int
    columns: tuple[_Column, ...]
    top: int = 52

    def panel_top(self, number: int) -> int:
        """The y of layer panel `number` (from 0)."""
        return self.top + number * (self.panel + _GAP)


def _geometry(plan: Plan, text_width: Callable[[str], int]) -> _MaskGeometry:
    column = max(4, min(16, 1100 // max(plan.token_count, 1)))
    rows = [module.name for module in plan.modules]
    label_width = max((text_width(f"{name} *") for name in rows), default=40) + 20
    columns = []
    turned = 0
    for block in plan.tokens:
        width = block.count * column
        upright = text_width(block.name) + 4 <= width
        if not upright:
            turned = max(turned, text_width(block.name))
        columns.append(_Column(label_width + block.start * column, width, block.name, upright))
    header = max(22, turned + 10)
    panel = 20 + header + len(rows) * _ROW
    width = label_width + plan.token_count * column + 20
    height = 52 + len(plan.layers) * (panel + _GAP)
    return _MaskGeometry(column, label_width, header, panel, width, height, tuple(columns))


def _caption(plan: Plan) -> tuple[str, str]:
    title = f"{plan.hierarchy}: attention masks ({plan.mask_mode})"
    key = (
        "rows: module slots; columns: tokens; "
        "blue: may attend (computed at this layer, *); grey: carries its own value"
    )
    return title, key


def mask_image(plan: Plan) -> PILImage.Image:
    """Each layer's mask as a grid (a row per module slot, a column per token), stacked."""
    from PIL import Image, ImageDraw, ImageFont

    try:
        font: Any = ImageFont.load_default(size=12)
    except (TypeError, OSError):  # a Pillow without FreeType: the small bitmap font
        font = ImageFont.load_default()
    probe = ImageDraw.Draw(Image.new("RGB", (1, 1)))

    def text_width(text: str) -> int:
        box = probe.textbbox((0, 0), text, font=font)
        return int(box[2] - box[0])

    g = _geometry(plan, text_width)
    image = Image.new("RGB", (g.width, g.height), "white")
    draw = ImageDraw.Draw(image)
    title, key = _caption(plan)
    draw.text((10, 8), title, fill=_INK, font=font)
    draw.text((10, 26), key, fill="#555555", font=font)
    rows = [module.name for module in plan.modules]
    for number, layer in enumerate(plan.layers):
        y0 = g.panel_top(number)
        draw.text((10, y0), f"layer {layer.index}: {', '.join(layer.active)}", fill=_INK, font=font)
        grid_top = y0 + 20 + g.header
        for column in g.columns:
            if column.upright:
                draw.line([(column.x, grid_top - g.header + 2), (column.x, grid_top)], fill=_INK)
                draw.text((column.x + 3, grid_top - 18), column.name, fill=_INK, font=font)
                continue
            # Turn the label up the column so that one-token blocks can be named too.
            label = Image.new("L", (text_width(column.name) + 4, 15), 0)
            ImageDraw.Draw(label).text((1, 0), column.name, fill=255, font=font)
            turned = label.rotate(90, expand=True)
            x = column.x + max(0, (column.width - turned.width) // 2) + 1
            image.paste(_INK, (x, grid_top - turned.height - 2), mask=turned)
        active = set(layer.active)
        for row, name in enumerate(rows):
            y = grid_top + row * _ROW
            draw.text((10, y + 1), name + (" *" if name in active else ""), fill=_INK, font=font)
            fill = _MASK_ON if name in active else _MASK_CARRY
            for index, allowed in enumerate(layer.mask[row]):
                x = g.label_width + index * g.column
                draw.rectangle(
                    [x, y, x + g.column - 1, y + _ROW - 1],
                    fill=fill if allowed else "white",
                    outline=_GRID if g.column >= 6 else None,
                )
        right = g.label_width + plan.token_count * g.column
        draw.rectangle([g.label_width, grid_top, right, grid_top + len(rows) * _ROW], outline=_INK)
    return image


def mask_png(plan: Plan) -> bytes:
    """The mask grids as PNG bytes."""
    buffer = io.BytesIO()
    mask_image(plan).save(buffer, format="PNG")
    return buffer.getvalue()


def mask_svg(plan: Plan) -> bytes:
    """The mask grids as a standalone SVG (no `dot` needed)."""
    # About 6.5 px per character at 11 px: close enough to lay out labels.
    g = _geometry(plan, lambda text: int(len(text) * 6.5) + 2)
    title, key = _caption(plan)
    out = [
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{g.width}" height="{g.height}" '
        f'font-family="{FONT}" font-size="11">',
        f'<rect width="{g.width}" height="{g.height}" fill="white"/>',
        f'<text x="10" y="18">{html.escape(title)}</text>',
        f'<text x="10" y="36" fill="#555555">{html.escape(key)}</text>',
    ]
    rows = [module.name for module in plan.modules]
    for number, layer in enumerate(plan.layers):
        y0 = g.panel_top(number)
        active_names = html.escape(", ".join(layer.active))
        out.append(f'<text x="10" y="{y0 + 12}">layer {layer.index}: {active_names}</text>')
        grid_top = y0 + 20 + g.header
        for column in g.columns:
            name = html.escape(column.name)
            if column.upright:
                out.append(
                    f'<line x1="{column.x}" y1="{grid_top - g.header + 2}" x2="{column.x}" '
                    f'y2="{grid_top}" stroke="{_INK}"/>'
                )
                out.append(f'<text x="{column.x + 3}" y="{grid_top - 6}">{name}</text>')
            else:
                x, y = column.x + column.width / 2 + 4, grid_top - 4
                out.append(f'<text transform="translate({x},{y}) rotate(-90)">{name}</text>')
        active = set(layer.active)
        for row, name in enumerate(rows):
            y = grid_top + row * _ROW
            mark = " *" if name in active else ""
            out.append(f'<text x="10" y="{y + 12}">{html.escape(name + mark)}</text>')
            fill = _MASK_ON if name in active else _MASK_CARRY
            for index, allowed in enumerate(layer.mask[row]):
                if allowed:
                    out.append(
                        f'<rect x="{g.label_width + index * g.column}" y="{y}" '
                        f'width="{g.column}" height="{_ROW}" fill="{fill}"/>'
                    )
        out.append(
            f'<rect x="{g.label_width}" y="{grid_top}" width="{plan.token_count * g.column}" '
            f'height="{len(rows) * _ROW}" fill="none" stroke="{_INK}"/>'
        )
    out.append("</svg>")
    return ("\n".join(out) + "\n").encode("utf-8")
