"""JSON read with its nesting bounded (offline.bounded_json): the depth measured as json parses it, strings and
escapes included, and a deep text refused before json.loads can recurse."""

from __future__ import annotations

import json
import random
import time

import pytest

from offline import bounded_json


def depth_of(value: object) -> int:
    if isinstance(value, dict):
        return 1 + max(map(depth_of, value.values()), default=0)
    if isinstance(value, list):
        return 1 + max(map(depth_of, value), default=0)
    return 0


def test_the_nesting_is_the_depth_json_reaches_brackets_in_strings_and_escapes_included() -> None:
    rng = random.Random(3)
    strings = ["a[b", 'q"[{', "\\", "\\\\[", 'x\\"[', "\u00e9[", "}}", "\u2028", ""]

    def value(depth: int) -> object:
        r = rng.random()
        if depth > 6 or r < 0.3:
            return rng.choice([1, None, 2.5, True, *strings])
        if r < 0.65:
            return [value(depth + 1) for _ in range(rng.randint(0, 3))]
        return {rng.choice(strings) + str(i): value(depth + 1) for i in range(rng.randint(0, 3))}

    for _ in range(2000):
        v = value(0)
        text = json.dumps(v, ensure_ascii=rng.random() < 0.5)
        assert bounded_json.nesting(text) == depth_of(v), text
    assert bounded_json.nesting('"[[["') == 0 and bounded_json.nesting("3") == 0 and bounded_json.nesting("") == 0
    assert bounded_json.nesting('["\\\\", [[]]]') == 3  # an escaped backslash does not escape the quote after it


def test_a_deep_text_is_refused_before_it_is_parsed_and_quickly() -> None:
    deep = "[" * 1_000_000 + "]" * 1_000_000
    with pytest.raises(RecursionError):
        json.loads(deep)  # what the bound is for
    start = time.process_time()
    with pytest.raises(bounded_json.TooDeepError, match="JSON nested 1000000 levels deep, at most 32 are read"):
        bounded_json.loads(deep, 32)
    assert time.process_time() - start < 1.0
    with pytest.raises(bounded_json.TooDeepError):  # an unfinished text as deep: json would recurse into it too
        bounded_json.loads("[" * 5000, 32)
    assert bounded_json.loads(json.dumps({"a": [[1, {"b": "[[[["}]]}), 4) == {"a": [[1, {"b": "[[[["}]]}
    with pytest.raises(ValueError, match="Expecting"):
        bounded_json.loads("[1,", 4)
    assert issubclass(bounded_json.TooDeepError, ValueError)
