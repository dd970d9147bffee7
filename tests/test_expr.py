"""The safe expression language (simwire.expr): values, exactness and every rejection."""

import math
import time
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from simwire.errors import DiagramError, ExpressionError
from simwire.expr import evaluate, to_float


# ----------------------------------------------------------------------------- values
@pytest.mark.parametrize("text, expected", [
    ("1 + 2*3", 7),
    ("(1 + 2)*3", 9),
    ("2**10", 1024),
    ("2**-2", Fraction(1, 4)),
    ("-3 - -4", 1),
    ("+5", 5),
    ("7/2", Fraction(7, 2)),
    ("1e-4", Fraction(1, 10000)),
    ("0.1 + 0.2", Fraction(3, 10)),        # exact, unlike floats
    ("1/3*3", 1),
    ("2.5e3", 2500),
])
def test_exact_arithmetic(text, expected):
    value = evaluate(text)
    assert isinstance(value, Fraction)
    assert value == expected


def test_sample_times_compare_exactly():
    assert evaluate("1/69.9") == Fraction(10, 699)
    ratio = evaluate("1/69.9") / evaluate("1/699")
    assert ratio == 10 and isinstance(ratio, Fraction) and ratio.denominator == 1


def test_yaml_floats_are_the_decimal_written():
    # YAML gives 0.1 as a float; it stands for 1/10 so that 0.1/0.01 is exactly 10
    assert evaluate(0.1) == Fraction(1, 10)
    assert evaluate(0.1) / evaluate(0.01) == 10
    assert evaluate(3) == 3 and isinstance(evaluate(3), Fraction)


@pytest.mark.parametrize("text, expected", [
    ("pi", math.pi),
    ("e", math.e),
    ("2*pi", 2 * math.pi),
    ("deg(180)", math.pi),
    ("deg(30)", math.pi / 6),
    ("sqrt(2)", math.sqrt(2)),
    ("sin(pi/2)", 1.0),
    ("cos(0)", 1.0),
    ("exp(1)", math.e),
    ("2**0.5", math.sqrt(2)),
    ("atan2(1, 1)", math.pi / 4),
])
def test_constants_and_functions(text, expected):
    assert float(evaluate(text)) == pytest.approx(expected, rel=1e-15)


def test_inf_is_a_constant():
    assert evaluate("inf") == math.inf
    assert evaluate("-inf") == -math.inf


def test_min_max_abs_stay_exact():
    assert evaluate("max(1/3, 1/4)") == Fraction(1, 3)
    assert evaluate("abs(-1/3)") == Fraction(1, 3)
    assert evaluate("min([3, 1, 2])") == 1


def test_diagram_parameter_names():
    names = {"T": Fraction(1, 100), "kp": 2.5, "v": [Fraction(1), Fraction(2)]}
    assert evaluate("2*T", names) == Fraction(1, 50)
    assert evaluate("kp*2", names) == 5.0
    assert evaluate("v*2", names) == [2, 4]
    # a parameter may shadow nothing but is found before the constants
    assert evaluate("e", {"e": Fraction(1, 2)}) == Fraction(1, 2)


def test_lists_are_vectors_and_matrices():
    assert evaluate("[1, 2, 3]") == [1, 2, 3]
    assert evaluate("[[1, 2], [3, 4]]") == [[1, 2], [3, 4]]
    assert evaluate("[1, 2] * 3") == [3, 6]
    assert evaluate("[1, 2] + [10, 20]") == [11, 22]
    assert evaluate("-[1, 2]") == [-1, -2]
    assert np.allclose(evaluate("deg([90, 180])"), [math.pi / 2, math.pi])
    assert to_float(evaluate("[[1, 2], [3, 4]]")).shape == (2, 2)


def test_yaml_lists_are_evaluated_elementwise():
    assert evaluate([1, "1/2", "2*pi"]) == [1, Fraction(1, 2), 2 * math.pi]
    assert evaluate([[1, 0], ["0", "1/4"]]) == [[1, 0], [0, Fraction(1, 4)]]


def test_multiline_text_is_one_expression():
    assert evaluate("[[1, 2],\n [3, 4]]") == [[1, 2], [3, 4]]


# ----------------------------------------------------------------------------- rejections
def rejected(text, names=None) -> str:
    with pytest.raises(ExpressionError) as info:
        evaluate(text, names)
    assert isinstance(info.value, DiagramError)   # the CLI exits 2 for it
    return str(info.value)


def test_attribute_access_is_rejected():
    message = rejected("().__class__")
    assert "attribute access" in message and "not allowed" in message


def test_dunder_chain_is_rejected():
    message = rejected("().__class__.__bases__[0].__subclasses__()")
    assert "not allowed" in message


def test_subscripts_are_rejected():
    message = rejected("v[0]", {"v": [1, 2]})
    assert "indexing" in message and "v[0]" in message


def test_lambda_is_rejected():
    assert "lambda not allowed" in rejected("(lambda: 1)()")


def test_comprehension_is_rejected():
    assert "comprehensions not allowed" in rejected("[x for x in [1, 2]]")


def test_keyword_arguments_are_rejected():
    message = rejected("max(1, 2, key=abs)")
    assert "keyword arguments are not allowed" in message and "by position" in message


def test_unknown_name_lists_the_known_ones():
    message = rejected("kq * 2", {"kp": 1})
    assert "unknown name 'kq'" in message
    assert "did you mean kp?" in message
    assert "pi" in message                       # the known names are listed


def test_unknown_function_lists_the_known_ones():
    message = rejected("sqr(4)")
    assert "unknown function 'sqr'" in message
    assert "did you mean sqrt" in message


def test_strings_are_rejected():
    assert "strings are not allowed" in rejected("'abc'")
    assert "strings" in rejected("f'{1}'")


def test_import_is_rejected():
    message = rejected("__import__('os')")
    assert "unknown function '__import__'" in message


def test_very_long_input_is_rejected():
    message = rejected("1+" * 5000 + "1")
    assert "longer than 2000 characters" in message
    assert len(message) < 300                    # does not echo the whole input


@pytest.mark.parametrize("text", ["(" * 500 + "1" + ")" * 500, "[" * 500 + "]" * 500,
                                  "-" * 1990 + "1", "1+" * 990 + "1"])
def test_deeply_nested_input_is_rejected_or_evaluated(text):
    try:
        value = evaluate(text)
    except ExpressionError as exc:
        assert "nested too deeply" in str(exc) or "syntax error" in str(exc)
    else:
        assert value in (1, -1, 991)


def test_deep_parentheses_are_a_syntax_error():
    assert "too many nested parentheses" in rejected("(" * 500 + "1" + ")" * 500)


@pytest.mark.parametrize("text, words", [
    ("1 < 2", "comparisons"),
    ("1 if 1 else 2", "conditional"),
    ("{1: 2}", "dicts"),
    ("{1}", "sets"),
    ("7 % 2", "operator '%'"),
    ("7 // 2", "operator '//'"),
    ("not 1", "operator 'not'"),
    ("True", "not a number"),
    ("None", "not a number"),
    ("1j", "complex"),
    ("", "empty expression"),
    ("   ", "empty expression"),
    ("1 +", "syntax error"),
    ("deg", "is a function"),
])
def test_other_constructs_are_rejected_with_a_reason(text, words):
    assert words in rejected(text)


@pytest.mark.parametrize("text, words", [
    ("1/0", "division by zero"),
    ("0**-1", "division by zero"),
    ("sqrt(-1)", "sqrt()"),
    ("log(0)", "log()"),
    ("(-8)**(1/3)", "negative number"),
    ("1e400", "too large"),
    ("10**400", "too large"),
    ("inf - inf", "NaN"),
    ("[1, 2] + [1]", "different lengths"),
])
def test_bad_arithmetic_is_an_expression_error(text, words):
    assert words in rejected(text)


@pytest.mark.parametrize("text", ["9**9**9", "2**2**2**2**2**2", "10**10**10", "0.5**10**9"])
def test_huge_powers_do_not_hang(text):
    start = time.perf_counter()
    try:
        value = evaluate(text)
    except ExpressionError as exc:
        assert "too large" in str(exc)
    else:
        assert value == 0.0
    assert time.perf_counter() - start < 1.0


@pytest.mark.parametrize("value, words", [
    (True, "boolean"), (None, "null"), ({"a": 1}, "mapping"), (float("nan"), "NaN"),
    (1 + 2j, "real number"), (object(), "object"),
])
def test_non_numeric_yaml_values(value, words):
    assert words in rejected(value)


def test_ragged_matrix_is_rejected_on_conversion():
    with pytest.raises(ExpressionError, match="same length"):
        to_float(evaluate("[[1, 2], [3]]"))


def test_huge_list_value_is_rejected():
    row = [1] * 1000
    with pytest.raises(ExpressionError, match="too large"):
        evaluate([row] * 1001)


# ----------------------------------------------------------------------------- fuzz
_ALPHABET = st.sampled_from(list("0123456789+-*/().,[]{}:;'\"_ eEjpisqrtdgxyab<>=%!@#\\\n\t")
                            + ["**", "pi", "sqrt(", "deg(", "__", "lambda", " for ", "1e308",
                               "9**", "inf", "[[", "]]", ".5"])


@settings(max_examples=300, deadline=None)
@given(st.one_of(st.text(max_size=60), st.lists(_ALPHABET, max_size=30).map("".join)))
def test_random_text_raises_only_expression_errors(text):
    try:
        value = evaluate(text, {"x": Fraction(1, 3), "y": [Fraction(1), 2.0]})
    except (ExpressionError, DiagramError):
        return
    # whatever evaluates is a number or a (nested) list of numbers, never NaN
    try:
        array = to_float(value)
    except ExpressionError:
        return
    assert not np.isnan(array).any()


@settings(max_examples=100, deadline=None)
@given(st.recursive(st.one_of(st.integers(), st.floats(), st.text(max_size=10), st.none(),
                              st.booleans()),
                    lambda children: st.lists(children, max_size=4)
                    | st.dictionaries(st.text(max_size=3), children, max_size=3), max_leaves=20))
def test_random_yaml_values_raise_only_expression_errors(value):
    try:
        to_float(evaluate(value))
    except (ExpressionError, DiagramError):
        pass
