"""Parsing of --polarization, --analyzer, --waveplate and --spectrum into dataclasses."""

import pytest

from cornersim.errors import CornersimError
from cornersim.polarization.options import (
    Analyzer,
    SourcePolarization,
    Spectrum,
    WavePlate,
    parse_analyzer,
    parse_polarization,
    parse_spectrum,
    parse_waveplate,
)


def test_good_values_parse():
    assert parse_polarization("unpolarized") == SourcePolarization()
    assert parse_polarization("linear:30") == SourcePolarization("linear", 30.0)
    assert parse_polarization(" Circular ") == SourcePolarization("circular")
    assert parse_analyzer("none") == Analyzer()
    assert parse_analyzer("linear:-12.5") == Analyzer("linear", -12.5)
    assert parse_analyzer("pbs:90") == Analyzer("pbs", 90.0)
    assert parse_waveplate("quarter:45") == WavePlate("quarter", 45.0)
    assert parse_spectrum("laser:632.8") == Spectrum("laser", 632.8)
    led = parse_spectrum("led:850:30")
    assert (led.kind, led.center_nm, led.fwhm_nm) == ("led", 850.0, 30.0)
    assert led.sigma_nm == pytest.approx(30.0 / 2.354820045, rel=1e-9)


@pytest.mark.parametrize(("parse", "text", "words"), [
    (parse_polarization, "linear", "needs one angle"),
    (parse_polarization, "linear:abc", "must be a number"),
    (parse_polarization, "linear:nan", "must be finite"),
    (parse_polarization, "elliptic:3", "unknown value"),
    (parse_polarization, "circular:5", "unknown value"),
    (parse_polarization, "", "empty value"),
    (parse_analyzer, "pbs", "needs one angle"),
    (parse_analyzer, "linear:1:2", "needs one angle"),
    (parse_analyzer, "circular:0", "unknown value"),
    (parse_waveplate, "half:45", "unknown value"),
    (parse_waveplate, "quarter:", "must be a number"),
    (parse_spectrum, "laser", "unknown value"),
    (parse_spectrum, "laser:-5", "must be positive"),
    (parse_spectrum, "led:600", "unknown value"),
    (parse_spectrum, "led:600:0", "must be positive"),
    (parse_spectrum, "led:600:400", "too wide"),
    (parse_spectrum, "sun", "unknown value"),
])
def test_bad_values_give_one_line_errors(parse, text, words):
    with pytest.raises(CornersimError) as err:
        parse(text)
    message = str(err.value)
    assert words in message and "\n" not in message
    assert message.startswith("--")


@pytest.mark.parametrize(("content", "words"), [
    ("wavelength_nm,power\n600,1\n", "at least two rows"),
    ("600,1\n590,1\n", "strictly increasing"),
    ("600,1\n610,-1\n", ">= 0"),
    ("600,0\n610,0\n", "not all zero"),
    ("600,1\n610,x\n", "line 2"),
    ("600,1,3\n610,1,3\n", "two finite numbers"),
])
def test_bad_spectrum_files(tmp_path, content, words):
    path = tmp_path / "s.csv"
    path.write_text(content)
    with pytest.raises(CornersimError) as err:
        parse_spectrum(str(path))
    assert words in str(err.value) and "\n" not in str(err.value)


def test_missing_spectrum_file(tmp_path):
    with pytest.raises(CornersimError, match="cannot read"):
        parse_spectrum(str(tmp_path / "none.csv"))


def test_spectrum_file_reads(tmp_path):
    path = tmp_path / "s.csv"
    path.write_text("# LED\nwavelength_nm,relative_power\n600,0\n610,1\n620,0\n")
    s = parse_spectrum(str(path))
    assert s.kind == "table" and s.wavelengths_nm == (600.0, 610.0, 620.0)
    assert s.center_nm == pytest.approx(610.0, abs=1e-12)  # symmetric triangle
