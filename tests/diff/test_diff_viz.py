"""`automa viz`: real `dot` renders, one node per item, Fig. 9 colours, mask grids from the plan."""

from __future__ import annotations

import io
import re
import shutil
import xml.etree.ElementTree as ET
from collections.abc import Callable
from pathlib import Path

import pytest
from PIL import Image

from automa_dsl import load
from compiler import lower
from tests.diff.conftest import LIBRARY, Result

needs_dot = pytest.mark.skipif(shutil.which("dot") is None, reason="graphviz `dot` is missing")
SVG = "{http://www.w3.org/2000/svg}"


def _nodes(svg: str) -> dict[str, ET.Element]:
    """The node groups of a graphviz SVG, by their title (the node id)."""
    root = ET.fromstring(svg)
    found = {}
    for group in root.iter(f"{SVG}g"):
        if group.get("class") == "node":
            title = group.find(f"{SVG}title")
            assert title is not None and title.text is not None
            found[title.text] = group
    return found


def _edges(svg: str) -> dict[str, ET.Element]:
    root = ET.fromstring(svg)
    return {
        group.findtext(f"{SVG}title") or "": group
        for group in root.iter(f"{SVG}g")
        if group.get("class") == "edge"
    }


def _outline(group: ET.Element) -> ET.Element:
    """The node's border: its first polygon (a box) or path (a rounded box)."""
    return next(e for e in group.iter() if e.tag in (f"{SVG}polygon", f"{SVG}path"))


@needs_dot
def test_svg_has_a_node_per_item_and_an_edge_per_source(
    cli: Callable[..., Result], tmp_path: Path
) -> None:
    out = tmp_path / "stack_dist.svg"
    result = cli("viz", str(LIBRARY / "stack_dist.hier"), "-o", str(out))
    assert result.status == 0, result.err
    svg = out.read_text()
    h = load(LIBRARY / "stack_dist.hier")
    expected = {f"n_{item.name}" for item in (*h.inputs, *h.modules)}
    assert set(_nodes(svg)) == expected
    sources = {(s.name, m.name) for m in h.modules for s in m.sources}
    assert set(_edges(svg)) == {f"n_{a}->n_{b}" for a, b in sources}
    # Each module shows its type and label.
    ctrl = ET.tostring(_nodes(svg)["n_TopLoc"], encoding="unicode")
    assert "point2d" in ctrl and "detect(Top)" in ctrl


@needs_dot
def test_modules_are_ranked_by_layer(cli: Callable[..., Result], tmp_path: Path) -> None:
    out = tmp_path / "g.svg"
    assert cli("viz", str(LIBRARY / "stack_dist.hier"), "-o", str(out)).status == 0
    nodes = _nodes(out.read_text())

    def y(name: str) -> float:
        text = next(nodes[f"n_{name}"].iter(f"{SVG}text"))
        return float(text.get("y", "0"))

    # Bottom to top: inputs, layer 1, layer 2 (the localisers), layer 3 (CTRL).
    assert y("Lang") == y("Image") == y("EE")
    assert y("Task") == y("Top") == y("Arm") < y("Lang")
    assert y("TopLoc") == y("BotLoc") < y("Top")
    assert y("CTRL") < y("TopLoc")


@needs_dot
def test_diff_picture_colours_added_removed_changed(
    cli: Callable[..., Result], tmp_path: Path
) -> None:
    out = tmp_path / "diff.svg"
    result = cli("viz", str(LIBRARY / "lift.hier"), str(LIBRARY / "stack.hier"), "-o", str(out))
    assert result.status == 0, result.err
    svg = out.read_text()
    nodes = _nodes(svg)
    # lift -> stack: Task, Top, Bottom, GreenLoc are new; Object is gone; RedLoc and CTRL changed.
    for name in ("Task", "Top", "Bottom", "GreenLoc"):
        assert _outline(nodes[f"n_{name}"]).get("stroke") == "red", name
    removed = _outline(nodes["x_Object"])
    assert removed.get("stroke") == "grey" and removed.get("stroke-dasharray")
    for name in ("RedLoc", "CTRL"):
        assert _outline(nodes[f"n_{name}"]).get("stroke") == "orange", name
    for name in ("Arm", "EE", "Lang", "Image"):
        assert _outline(nodes[f"n_{name}"]).get("stroke") == "black", name
    edges = _edges(svg)
    removed_edge = _outline(edges["x_Object->n_RedLoc"])
    assert removed_edge.get("stroke") == "grey" and removed_edge.get("stroke-dasharray")
    assert _outline(edges["n_GreenLoc->n_CTRL"]).get("stroke") == "red"
    assert _outline(edges["n_Arm->n_CTRL"]).get("stroke") == "black"


@needs_dot
def test_a_rename_is_drawn_as_a_change(cli: Callable[..., Result], tmp_path: Path) -> None:
    out = tmp_path / "d.svg"
    args = ("viz", str(LIBRARY / "stack.hier"), str(LIBRARY / "stack_dist.hier"), "-o", str(out))
    assert cli(*args).status == 0
    nodes = _nodes(out.read_text())
    assert _outline(nodes["n_TopLoc"]).get("stroke") == "orange"
    assert "was RedLoc" in ET.tostring(nodes["n_TopLoc"], encoding="unicode")
    assert "x_RedLoc" not in nodes


@needs_dot
def test_png_opens_as_an_image(cli: Callable[..., Result], tmp_path: Path) -> None:
    out = tmp_path / "g.png"
    assert cli("viz", str(LIBRARY / "sort.hier"), "-o", str(out)).status == 0
    with Image.open(out) as image:
        assert image.format == "PNG"
        assert image.width > 200 and image.height > 100


def test_dot_source_needs_no_binary(
    cli: Callable[..., Result], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("PATH", str(tmp_path))
    printed = cli("viz", str(LIBRARY / "lift.hier"))
    assert printed.status == 0
    assert printed.out.startswith("digraph hierarchy {")
    assert len(re.findall(r"^\s+n_\w+ \[", printed.out, re.M)) == 7
    written = tmp_path / "lift.dot"
    assert cli("viz", str(LIBRARY / "lift.hier"), "-o", str(written)).status == 0
    assert written.read_text() == printed.out


def test_missing_dot_says_how_to_install_it(
    cli: Callable[..., Result], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("PATH", str(tmp_path))
    result = cli("viz", str(LIBRARY / "lift.hier"), "-o", str(tmp_path / "x.svg"))
    assert result.status == 2
    assert "apt-get install graphviz" in result.err
    assert len(result.err.strip().splitlines()) == 1
    assert not (tmp_path / "x.svg").exists()


def test_bad_output_name_and_invalid_hierarchy(cli: Callable[..., Result], tmp_path: Path) -> None:
    bad = cli("viz", str(LIBRARY / "lift.hier"), "-o", str(tmp_path / "x.jpg"))
    assert bad.status == 2 and ".svg, .png, .dot" in bad.err
    broken = tmp_path / "b.hier"
    broken.write_text((LIBRARY / "lift.hier").read_text().replace("<- RedLoc, Arm", "<- Nope, Arm"))
    invalid = cli("viz", str(broken), "-o", str(tmp_path / "b.svg"))
    assert invalid.status == 2 and "E102" in invalid.err


def test_mask_png_is_drawn_from_the_plan(cli: Callable[..., Result], tmp_path: Path) -> None:
    out = tmp_path / "masks.png"
    result = cli("viz", "--masks", str(LIBRARY / "stack_dist.hier"), "-o", str(out))
    assert result.status == 0, result.err
    with Image.open(out) as image:
        assert image.format == "PNG"
        colours = dict((c, n) for n, c in image.convert("RGB").getcolors(1 << 24) or [])
    assert colours.get((0x25, 0x63, 0xEB), 0) > 0  # allowed keys of active modules
    plan = lower(load(LIBRARY / "stack_dist.hier"), "hard")
    taller = tmp_path / "h1.png"
    assert cli("viz", "--masks", str(LIBRARY / "lift.hier"), "-o", str(taller)).status == 0
    with Image.open(taller) as lift_image, Image.open(out) as dist_image:
        # lift has fewer modules (rows) in as many layers as stack_dist.
        assert len(lower(load(LIBRARY / "lift.hier")).layers) == len(plan.layers)
        assert lift_image.height < dist_image.height


def test_mask_svg_has_one_cell_per_allowed_key(cli: Callable[..., Result], tmp_path: Path) -> None:
    out = tmp_path / "masks.svg"
    assert cli("viz", "--masks", str(LIBRARY / "stack_dist.hier"), "-o", str(out)).status == 0
    svg = out.read_text()
    ET.fromstring(svg)  # well-formed
    plan = lower(load(LIBRARY / "stack_dist.hier"), "hard")
    allowed = sum(sum(row) for layer in plan.layers for row in layer.mask)
    cells = len(re.findall(r'<rect x="\d+" y="\d+" width="\d+" height="16" fill="#', svg))
    assert cells == allowed
    soft = tmp_path / "soft.svg"
    args = ("viz", "--masks", "--mask-mode", "soft", str(LIBRARY / "stack_dist.hier"))
    assert cli(*args, "-o", str(soft)).status == 0
    full = len(plan.layers) * len(plan.modules) * plan.token_count
    assert len(re.findall(r'height="16" fill="#', soft.read_text())) == full


def test_masks_need_an_image_name(cli: Callable[..., Result]) -> None:
    result = cli("viz", "--masks", str(LIBRARY / "lift.hier"))
    assert result.status == 2 and "-o masks.png" in result.err


def test_diff_picture_png_bytes_are_an_image(tmp_path: Path) -> None:
    if shutil.which("dot") is None:
        pytest.skip("graphviz `dot` is missing")
    from automa_dsl.viz import diff_graph, render

    data = render(diff_graph(load(LIBRARY / "h1.hier"), load(LIBRARY / "h2.hier")), "png")
    with Image.open(io.BytesIO(data)) as image:
        assert image.format == "PNG"
