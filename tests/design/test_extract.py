"""Answers are data: each shape an LLM answer takes is handled or refused clearly."""

from __future__ import annotations

import json

import pytest

from automa_dsl import analyse_text, load
from automa_dsl.design import AnswerProblem, AnswerTooLarge, extract
from automa_dsl.design.backends import Answer
from automa_dsl.design.loop import judge
from automa_dsl.jsonio import to_json

from .conftest import LIBRARY

CAP = 256 * 1024
LIFT = (LIBRARY / "lift.hier").read_text(encoding="utf-8")


def test_a_plain_file_is_taken_whole() -> None:
    found = extract(LIFT, CAP)
    assert found.form == "hier"
    assert found.notes == ()
    assert analyse_text(found.text).ok


def test_prose_around_a_fenced_block_is_set_aside() -> None:
    answer = f"Sure! Here it is:\n\n```hier\n{LIFT}```\n\nThe localiser reads Object first."
    found = extract(answer, CAP)
    assert found.text.strip() == LIFT.strip()
    assert "text around the code block was ignored" in found.notes


def test_prose_around_an_unfenced_hierarchy_keeps_its_comments() -> None:
    answer = f"My design follows.\n{LIFT}\nHope this helps: the {{object}} slot names the block."
    found = extract(answer, CAP)
    assert found.text.startswith("# Lift a block")
    assert found.text.rstrip().endswith("}")
    assert analyse_text(found.text).hierarchy == load(LIBRARY / "lift.hier")


def test_a_brace_inside_a_string_or_comment_does_not_end_the_block() -> None:
    tricky = LIFT.replace('"Finds the red cube', '"Finds } the red cube').replace(
        "# 8 x 8 = 64 patch tokens", "# a } in a comment"
    )
    found = extract(f"Answer:\n{tricky}\nDone.", CAP)
    assert analyse_text(found.text).ok


def test_reasoning_blocks_are_set_aside() -> None:
    answer = f"<think>maybe hierarchy x {{ is wrong</think>\n```hier\n{LIFT}```"
    found = extract(answer, CAP)
    assert analyse_text(found.text).ok
    assert "the model's reasoning block was set aside" in found.notes


def test_json_is_recognised_fenced_or_bare() -> None:
    as_json = to_json(load(LIBRARY / "sort.hier"))
    assert extract(f"```json\n{as_json}\n```", CAP).form == "json"
    assert extract(as_json, CAP).form == "json"


def test_json_answer_is_accepted_when_it_validates() -> None:
    sort = load(LIBRARY / "sort.hier")
    current, checked = judge(Answer(f"Here:\n```json\n{to_json(sort)}\n```"), 1, CAP)
    assert current.ok and checked is not None
    assert checked[0] == sort
    assert analyse_text(checked[1]).hierarchy == sort


def test_json_that_is_not_a_hierarchy_is_refused_with_its_path() -> None:
    data = json.loads(to_json(load(LIBRARY / "sort.hier")))
    data["modules"][1]["type"]["kind"] = "pixel"
    current, checked = judge(Answer(json.dumps(data)), 1, CAP)
    assert checked is None
    assert current.errors and "modules.1.type" in current.feedback()
    listing = judge(Answer('["lift", "stack"]'), 1, CAP)[0]
    assert listing.problem is not None and "JSON but not a hierarchy" in listing.problem


def test_two_different_hierarchies_are_refused() -> None:
    stack = (LIBRARY / "stack.hier").read_text(encoding="utf-8")
    with pytest.raises(AnswerProblem, match="2 different hierarchies"):
        extract(f"```hier\n{LIFT}```\nor\n```hier\n{stack}```", CAP)
    # The same block twice is one answer.
    assert extract(f"```hier\n{LIFT}```\nagain:\n```hier\n{LIFT}```", CAP).form == "hier"


def test_non_utf8_bytes_are_refused_with_the_offset() -> None:
    with pytest.raises(AnswerProblem, match=r"not valid UTF-8 \(byte 0xff at offset 10\)"):
        extract(b"hierarchy \xff {", CAP)


def test_undecodable_characters_in_text_are_refused() -> None:
    # What a server's bad bytes become after a lenient decode of the HTTP body.
    with pytest.raises(AnswerProblem, match="not valid UTF-8 text"):
        extract("hierarchy x \udcff {", CAP)


def test_answers_over_the_cap_are_refused_unparsed() -> None:
    with pytest.raises(AnswerTooLarge, match="over the 1,000-byte cap"):
        extract("#" * 1001, 1000)
    with pytest.raises(AnswerTooLarge):
        extract(b"#" * 1001, 1000)


@pytest.mark.parametrize(
    ("answer", "says"),
    [
        ("", "the answer is empty"),
        ("I cannot help with that.", "holds no hierarchy"),
        ("```python\nprint('hello')\n```", "holds no hierarchy"),
    ],
)
def test_answers_without_a_hierarchy_get_a_plain_problem(answer: str, says: str) -> None:
    with pytest.raises(AnswerProblem, match=says):
        extract(answer, CAP)


def test_code_in_an_answer_stays_text(tmp_path) -> None:
    marker = tmp_path / "ran"
    payload = f"__import__('pathlib').Path({str(marker)!r}).write_text('x')"
    doc = payload.replace("\\", "\\\\").replace('"', '\\"')
    hier = LIFT.replace(
        '"Finds the red cube in the image; Fig. 9 grows it into the stacking localisers."',
        f'"{doc}"',
    )
    answer = f"```python\n{payload}\n```\n```hier\n{hier}```"
    current, checked = judge(Answer(answer), 1, CAP)
    assert checked is not None, current.feedback()
    module = checked[0].module("RedLoc")
    assert module is not None and module.doc == payload
    assert not marker.exists()
