"""`analyse`: the checked graph with layers, as the compiler reads it."""

from __future__ import annotations

import pytest

from automa_dsl import HierError, analyse, load

from .support import LIBRARY, VALID, edit


def test_layers_depth_and_modules_per_layer() -> None:
    graph = analyse(load(VALID))
    assert graph.layers == {
        "Lang": 0,
        "Image": 0,
        "EE": 0,
        "Object": 1,
        "ObjLoc": 2,
        "Arm": 1,
        "CTRL": 3,
    }
    assert graph.depth == 3
    assert [graph.modules_at(layer) for layer in (1, 2, 3)] == [
        ["Object", "Arm"],
        ["ObjLoc"],
        ["CTRL"],
    ]
    assert set(graph.graph.predecessors("ObjLoc")) == {"Image", "Object"}


def test_analyse_refuses_an_invalid_hierarchy() -> None:
    hierarchy = load(VALID).model_copy(update={"output": "Arm"})
    with pytest.raises(HierError) as raised:
        analyse(hierarchy)
    assert [d.code for d in raised.value.errors] == ["E302"]


def test_every_library_hierarchy_has_a_graph() -> None:
    for path in sorted(LIBRARY.glob("*.hier")):
        graph = analyse(load(path))
        output = graph.hierarchy.output
        assert output is not None and graph.layers[output] == graph.depth, path.name


def test_warnings_do_not_stop_analyse() -> None:
    text = edit(VALID, "<- ObjLoc, Arm ", "<- ObjLoc      ")
    assert analyse(load(text)).modules_at(1) == ["Object", "Arm"]
