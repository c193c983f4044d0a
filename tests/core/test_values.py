"""The text rule and the number rule every value from outside meets (server.core.values)."""

import json

import pytest
from hypothesis import given
from hypothesis import strategies as st

from server.core.values import INT64_MAX, INT64_MIN, MAX_DEPTH, ValueRefused, load_json, text_problem


@pytest.mark.parametrize(
    ("text", "kind"),
    [
        ("a\ud800b", "lone surrogate"),
        ("nul\x00", "NUL"),
        ("bell\x07", "control character"),
        ("\u202etxt.exe", "bidirectional control"),
        ("\u2066isolated\u2069", "bidirectional control"),
        ("\u200fmark", "bidirectional control"),
        ("zero\u200bwidth", "invisible format character"),
        ("\ufeffbom", "invisible format character"),
    ],
)
def test_text_that_hides_what_it_says_or_cannot_be_stored_is_named(text, kind):
    problem = text_problem(text)
    assert problem is not None and kind in problem and "U+" in problem


@pytest.mark.parametrize(
    "text", ["grasp-cube", "two\nlines\tand a tab", "שלום עולם", "مرحبا", "می‌خواهم", "👨‍👩‍👧", "é ü ß 中文", ""]
)
def test_the_worlds_scripts_and_emoji_are_kept(text):
    assert text_problem(text) is None  # RTL letters are text, not controls; ZWNJ and ZWJ stay


@given(st.text(st.characters(codec="utf-8", exclude_categories=("Cc", "Cf", "Cs", "Co", "Cn"))))
def test_printable_utf8_text_passes(text):
    assert text_problem(text) is None


@pytest.mark.parametrize(
    ("body", "says"),
    [
        ('{"a": NaN}', "NaN is not a JSON number"),
        ('{"a": [1, Infinity]}', "Infinity is not a JSON number"),
        ('{"a": 1e400}', "not a finite number"),
        ('{"a": 1, "a": 2}', 'the key "a" appears twice'),
        (f'{{"id": {INT64_MAX + 1}}}', "outside the 64-bit integers"),
        (f'{{"id": {INT64_MIN - 1}}}', "outside the 64-bit integers"),
        ('{"notes": "a\\ud800b"}', "lone surrogate"),
        ('{"\\u0000": 1}', "a key holds U+0000"),
        ("[" * (MAX_DEPTH + 2) + "]" * (MAX_DEPTH + 2), "nested deeper"),
        ("[" * 100_000 + "]" * 100_000, "nested deeper"),
        (b'{"a": "\xff"}', "not UTF-8"),
        ('{"a": ', "not valid JSON"),
    ],
)
def test_a_body_is_refused_naming_where_and_why(body, says):
    with pytest.raises(ValueRefused) as refused:
        load_json(body)
    assert says in str(refused.value) and refused.value.loc[0] == "body"


def test_the_place_named_is_the_fields_path():
    with pytest.raises(ValueRefused) as refused:
        load_json(json.dumps({"tags": ["ok", "bad\u202e"]}))
    assert refused.value.loc == ("body", "tags", 1)


@given(st.integers(INT64_MIN, INT64_MAX), st.floats(allow_nan=False, allow_infinity=False), st.booleans())
def test_what_the_rules_keep_is_read_as_json_reads_it(integer, number, flag):
    value = {"i": integer, "x": number, "b": flag, "rows": [[number] * 3], "s": "grasp"}
    assert load_json(json.dumps(value)) == value
