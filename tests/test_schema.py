"""cornersim.schema: every kind of check, the one-line message, the docs table, shipped configs."""

import dataclasses
import math
import pathlib
import tomllib

import numpy as np
import pytest

from cornersim import schema
from cornersim.dataset.config import SCHEMA, config_table, validate_config
from cornersim.errors import CornersimError
from cornersim.schema import Field, check, param, validate

ROOT = pathlib.Path(__file__).resolve().parents[1]


def ok(field, value):
    try:
        check(field, value, "x")
    except CornersimError:
        return False
    return True


def test_bounds_open_and_closed():
    tilt = Field(kind=float, lo=0.0, hi=90.0, hi_open=True)
    assert [ok(tilt, v) for v in (0.0, 89.999, 90.0, -1e-12, 45)] == [
        True, True, False, False, True]
    positive = Field(kind=float, lo=0.0, lo_open=True)
    assert [ok(positive, v) for v in (0.0, 1e-300, 1e300, -1.0)] == [False, True, True, False]
    upper = Field(kind=float, hi=1.0, hi_open=True)
    assert [ok(upper, v) for v in (1.0, 0.999, -1e9)] == [False, True, True]


def test_finite():
    any_number = Field(kind=float)
    assert [ok(any_number, v) for v in (0.0, -1e308, math.inf, -math.inf, math.nan)] == [
        True, True, False, False, False]
    unbounded = Field(kind=float, finite=False, lo=0.0)
    assert [ok(unbounded, v) for v in (math.inf, -math.inf, math.nan)] == [True, False, False]


def test_types_and_integers():
    real, whole, strict = Field(kind=float), Field(kind=float, integer=True), Field(kind=int)
    assert [ok(real, v) for v in (1, 1.5, np.float32(2), True, "1", None)] == [
        True, True, True, False, False, False]
    assert [ok(whole, v) for v in (3, 3.0, 2.5, np.int64(4), True)] == [
        True, True, False, True, False]
    assert [ok(strict, v) for v in (3, 3.0, np.int64(4), True, False)] == [
        True, False, True, False, False]
    flag = Field(kind=bool)
    assert [ok(flag, v) for v in (True, False, 1, 0, "true")] == [True, True, False, False, False]
    text = Field(kind=str, nonempty=True)
    assert [ok(text, v) for v in ("a", "", "  ", 3)] == [True, False, False, False]


def test_power_of_two():
    refine = Field(kind=float, power_of_two=True)
    good, bad = (1, 2, 4, 1024, 4.0, np.int64(64)), (0, 3, 6, -2, 2.5, 0.5, math.inf)
    assert all(ok(refine, v) for v in good) and not any(ok(refine, v) for v in bad)


def test_choices_also_optional():
    coating = Field(kind=str, choices=("tir", "silver"))
    assert [ok(coating, v) for v in ("tir", "silver", "gold", "")] == [True, True, False, False]
    sigma = Field(kind=float, lo=0.75, hi=10.0, also=(0.0,))
    assert [ok(sigma, v) for v in (0.0, 0.5, 0.75, 10.0, 10.5)] == [
        True, False, True, True, False]
    optional = Field(kind=float, lo=0.0, lo_open=True, optional=True)
    assert ok(optional, None) and not ok(Field(kind=float), None) and not ok(optional, 0.0)


def test_sequences():
    sizes = Field(kind=tuple, nonempty=True, unique=True,
                  item=Field(kind=float, lo=0.0, lo_open=True))
    assert ok(sizes, (0.01, 0.02)) and ok(sizes, [0.01])
    assert not ok(sizes, ()) and not ok(sizes, (0.01, 0.01)) and not ok(sizes, (0.01, -1.0))
    assert not ok(sizes, 0.01) and not ok(sizes, "0.01")
    with pytest.raises(CornersimError, match=r"got -1\.0$"):
        check(sizes, (0.01, -1.0, 0.02), "--sizes")  # the offending item is named
    assert ok(Field(kind=list), []) and not ok(Field(kind=list, nonempty=True), [])


@pytest.mark.parametrize("field, value, name, text", [
    (Field(kind=float, lo=0.0, lo_open=True, unit="mm"), -1.0, "--l",
     "--l must be a finite number > 0 mm, got -1.0"),
    (Field(kind=float, lo=0.0, hi=90.0, hi_open=True, unit="deg"), 90, "config key poses.t",
     "config key poses.t must be a number in [0, 90) deg, got 90"),
    (Field(kind=int, lo=1, hi=16), 17, "sensor parameter 'bits'",
     "sensor parameter 'bits' must be an integer in [1, 16], got 17"),
    (Field(kind=str, choices=("tir", "silver")), "gold", "cube.coating",
     "cube.coating must be one of 'tir', 'silver', got 'gold'"),
    (Field(kind=float, power_of_two=True), 3, "--refine", "--refine must be a power of two, got 3"),
    (Field(kind=float, lo=0.75, hi=10.0, also=(0.0,), unit="px"), 0.5, "--psf-sigma-px",
     "--psf-sigma-px must be 0 or a number in [0.75, 10] px, got 0.5"),
    (Field(kind=float, lo=0.0, lo_open=True, optional=True), math.nan, "--field-mm",
     "--field-mm must be a finite number > 0, or none, got nan"),
    (Field(kind=bool), 1, "ar", "ar must be true or false, got 1"),
    (Field(kind=tuple, nonempty=True, unique=True, item=Field(kind=float, lo=0.0)), (1.0, 1.0),
     "--sizes", "--sizes must be a non-empty list of distinct values, each a finite number >= 0, "
     "got 1.0"),
])
def test_error_is_one_line_naming_the_key(field, value, name, text):
    with pytest.raises(CornersimError) as info:
        check(field, value, name)
    assert str(info.value) == text and "\n" not in str(info.value)


def test_validate_mapping_fills_defaults_converts_and_refuses_unknown_keys():
    spec = {"a_mm": Field(kind=float, default=1.0, lo=0.0), "k": Field(kind=int, default=2),
            "xs": Field(kind=list, default=[])}
    out = validate({"k": 5, "a_mm": 3}, spec)
    assert out == {"k": 5, "a_mm": 3.0, "xs": []}
    assert list(out) == ["k", "a_mm", "xs"]  # given keys first, then defaults in spec order
    assert isinstance(out["a_mm"], float) and isinstance(out["k"], int)
    assert validate({}, spec)["xs"] is not spec["xs"].default  # a default list is copied
    with pytest.raises(CornersimError, match=r"^unknown sec\.b; known: a_mm, k, xs$"):
        validate({"b": 1}, spec, name="sec.{key}")
    with pytest.raises(CornersimError, match=r"^KEY A_MM must be a finite number >= 0, got -1$"):
        validate({"a_mm": -1}, spec, name=lambda key: f"KEY {key.upper()}")


@dataclasses.dataclass(frozen=True)
class _Demo:
    field_mm: float = param(float, 2.0, "side of the field", unit="mm", lo=0.0, lo_open=True)
    theta_max_deg: float = param(float, 20.0, "largest tilt", unit="deg", lo=0.0, hi=50.0)
    note: str = "free"  # not declared: not checked


def test_validate_dataclass_from_its_declared_fields():
    assert _Demo.field_mm == 2.0  # param() keeps the class default
    assert list(schema.spec_of(_Demo)) == ["field_mm", "theta_max_deg"]
    assert validate(_Demo()) == {"field_mm": 2.0, "theta_max_deg": 20.0}
    names = schema.flag_names(theta_max_deg="--theta-max")
    assert names("field_mm") == "--field-mm" and names("theta_max_deg") == "--theta-max"
    with pytest.raises(CornersimError, match=r"^--theta-max must be a number in \[0, 50\] deg"):
        validate(_Demo(theta_max_deg=60.0), name=names)
    with pytest.raises(CornersimError, match=r"^--field-mm must"):
        validate(_Demo(field_mm=0.0), name=names)


def test_doc_table():
    assert schema.doc_table(_Demo, name="--{key}") == (
        "| key | type | default | unit | allowed | meaning |\n"
        "| --- | --- | --- | --- | --- | --- |\n"
        "| `--field_mm` | float | `2.0` | mm | > 0 | side of the field |\n"
        "| `--theta_max_deg` | float | `20.0` | deg | in [0, 50] | largest tilt |\n")
    table = config_table()
    rows = table.splitlines()[2:]
    assert len(rows) == sum(len(keys) for keys in SCHEMA.values())
    assert "| `cube.l_mm` | float | `12.1` | mm | > 0 |" in table
    assert '| `cube.coating` | str | `"tir"` |  | ' in table


def test_datasets_readme_holds_the_generated_table():
    text = (ROOT / "datasets" / "README.md").read_text(encoding="utf-8")
    assert config_table() in text, "regenerate it with cornersim.dataset.config.config_table()"


@pytest.mark.parametrize("path", sorted((ROOT / "datasets").glob("*.toml")), ids=lambda p: p.name)
def test_every_key_of_the_shipped_configs_validates(path):
    raw = tomllib.loads(path.read_text(encoding="utf-8"))
    checked = 0
    for section, value in raw.items():
        given = value if isinstance(value, dict) else {section: value}
        keys = SCHEMA[section] if isinstance(value, dict) else SCHEMA[""]
        for key, v in given.items():
            check(keys[key], v, key)
            checked += 1
    assert checked >= 3
    out = validate_config(raw)
    for section, value in raw.items():  # every given value comes back, as given
        if isinstance(value, dict):
            assert all(out[section][k] == v for k, v in value.items())
        else:
            assert out[section] == value
