"""The device-export reader's locale handling: dates, encodings, ranges, columns."""

from __future__ import annotations

import unicodedata

import pytest

from bayesmuscle.errors import InputError
from bayesmuscle.inference.tap import TapPrior
from bayesmuscle.recording import (
    MAX_DECREMENT,
    MAX_FREQUENCY_HZ,
    MIN_DECREMENT,
    MIN_FREQUENCY_HZ,
    read_device_export,
)
from bayesmuscle.textio import decode_text

HEADER = "Measurement time,Subject,Pattern,Side,State,Frequency,Stiffness,Decrement\n"


def _export(tmp_path, rows: list[str], header: str = HEADER, name: str = "e.csv", enc="utf-8"):
    p = tmp_path / name
    p.write_bytes((header + "".join(r + "\n" for r in rows)).encode(enc))
    return p


def _taps(date: str, subject: str = "S01", n: int = 2) -> list[str]:
    return [f"{date},{subject},P,Left,Relaxed,15.{i},300,1.1{i}" for i in range(n)]


# ----------------------------------------------------------------------------- dates
def test_iso_dates_are_year_month_day(tmp_path):
    df = read_device_export(_export(tmp_path, _taps("2026-03-09") + _taps("2026-03-10 09:30")))
    assert list(df["date"]) == ["2026-03-09"] * 2 + ["2026-03-10"] * 2
    t = df["measurement_time"].iloc[2]
    assert (t.month, t.day, t.hour, t.minute) == (3, 10, 9, 30)
    assert df.attrs["date_order"] == "iso"


def test_ambiguous_dates_need_an_order(tmp_path):
    path = _export(tmp_path, _taps("09/03/2026") + _taps("10/03/2026"))
    with pytest.raises(InputError, match=r"line 2.*day-first.*month-first.*--dayfirst"):
        read_device_export(path)
    assert set(read_device_export(path, dayfirst=True)["date"]) == {"2026-03-09", "2026-03-10"}
    assert set(read_device_export(path, dayfirst=False)["date"]) == {"2026-09-03", "2026-10-03"}


def test_one_unambiguous_date_settles_the_column(tmp_path):
    path = _export(tmp_path, _taps("09/03/2026") + _taps("16/03/2026"))
    df = read_device_export(path)
    assert set(df["date"]) == {"2026-03-09", "2026-03-16"}
    assert df.attrs["date_order"] == "day-first"
    with pytest.raises(InputError, match=r"line 4.*can only be day-first.*--monthfirst"):
        read_device_export(path, dayfirst=False)
    us = _export(tmp_path, _taps("03/09/2026") + _taps("03/16/2026"), name="us.csv")
    assert set(read_device_export(us)["date"]) == {"2026-03-09", "2026-03-16"}


def test_contradictory_and_bad_dates_are_refused(tmp_path):
    mixed = _export(tmp_path, _taps("16/03/2026") + _taps("03/16/2026"))
    with pytest.raises(InputError, match="mixes day-first"):
        read_device_export(mixed)
    bad = _export(tmp_path, _taps("next tuesday"), name="b.csv")
    with pytest.raises(InputError, match=r"line 2.*'next tuesday' is not a date"):
        read_device_export(bad)
    impossible = _export(tmp_path, _taps("2026-02-30"), name="c.csv")
    with pytest.raises(InputError, match="not a valid date"):
        read_device_export(impossible)


def test_bundled_export_is_day_first():
    from tests.test_export import EXPORT

    df = read_device_export(EXPORT)
    assert df.attrs["date_order"] == "day-first"
    assert df["date"].iloc[0] == "2026-03-09"  # the file's 09/03/2026, settled by 16/03/2026


# ------------------------------------------------------------------------- encodings
NAMES = ["Иванов", "José Müller"]


def test_windows_1251_export_is_recognised_and_reported(tmp_path):
    rows = [f"2026-03-09,{NAMES[0]},P,Left,Relaxed,15.{i},300,1.1{i}" for i in range(2)]
    utf8 = read_device_export(_export(tmp_path, rows, name="u.csv"))
    cp = read_device_export(_export(tmp_path, rows, name="w.csv", enc="cp1251"))
    assert list(cp["subject"]) == list(utf8["subject"]) == [NAMES[0]] * 2
    assert cp.attrs["encoding"] == "windows-1251" and cp.attrs["encoding_guessed"]
    assert not utf8.attrs["encoding_guessed"]
    western = [f"2026-03-09,{NAMES[1]},P,Left,Relaxed,15.{i},300,1.1{i}" for i in range(2)]
    w = read_device_export(_export(tmp_path, western, name="x.csv", enc="cp1252"))
    assert list(w["subject"]) == [NAMES[1]] * 2 and w.attrs["encoding"] == "windows-1252"


def test_given_encoding_is_used_and_undecodable_text_refused(tmp_path):
    rows = [f"2026-03-09,{NAMES[0]},P,Left,Relaxed,15.{i},300,1.1{i}" for i in range(2)]
    path = _export(tmp_path, rows, enc="cp1251")
    df = read_device_export(path, encoding="cp1251")
    assert df["subject"].iloc[0] == NAMES[0] and not df.attrs["encoding_guessed"]
    with pytest.raises(InputError, match=r"line 2.*not valid utf-8.*--encoding"):
        read_device_export(path, encoding="utf-8")
    with pytest.raises(InputError, match="not a known encoding"):
        read_device_export(path, encoding="klingon")
    with pytest.raises(InputError, match="neither"):
        decode_text(b"Subject\n\x81\x8d\x98\x90 \x9d\x8f\n", "junk.csv")
    with pytest.raises(InputError, match="control"):
        decode_text(b"Subject\nS\x07\n", "bell.csv")


def test_names_are_nfc_normalised(tmp_path):
    nfd = unicodedata.normalize("NFD", "José")
    rows = [f"2026-03-09,{s},P,Left,Relaxed,15.1,300,1.1" for s in (nfd, "José")]
    df = read_device_export(_export(tmp_path, rows))
    assert df["subject"].nunique() == 1


# --------------------------------------------------------------------------- values
def test_export_ranges_are_the_tap_paths():
    prior = TapPrior()
    assert prior.beta == (MIN_DECREMENT, MAX_DECREMENT)
    assert prior.f_hz == (MIN_FREQUENCY_HZ, MAX_FREQUENCY_HZ)


@pytest.mark.parametrize(
    ("cells", "match"),
    [
        ("1.257,300,1.1", r"line 2.*Frequency '1.257' is outside.*6-60 Hz.*thousands"),
        ("5000,300,1.1", r"Frequency '5000' is outside"),
        ("15.1,300,50", r"Decrement '50' is outside.*0.1-3"),
        ("15.1,3,1.1", r"Stiffness '3' is outside"),
    ],
)
def test_values_outside_the_physical_range_are_refused(tmp_path, cells, match):
    path = _export(tmp_path, [f"2026-03-09,S,P,Left,Relaxed,{cells}"])
    with pytest.raises(InputError, match=match):
        read_device_export(path)


def test_mixed_decimal_marks_are_refused(tmp_path):
    header = HEADER.replace(",", ";")
    rows = [f"2026-03-09;S;P;Left;Relaxed;15,{i};1.257;1,1{i}" for i in range(3)]
    with pytest.raises(InputError, match=r"'1.257' uses a decimal point.*decimal comma"):
        read_device_export(_export(tmp_path, rows, header=header))
    both = ["2026-03-09;S;P;Left;Relaxed;15,1;1.257,5;1,1"]
    with pytest.raises(InputError, match="both a decimal point and a comma"):
        read_device_export(_export(tmp_path, both, header=header, name="b.csv"))


def test_resolution_of_each_column(tmp_path):
    df = read_device_export(_export(tmp_path, _taps("2026-03-09")))
    assert df.attrs["resolution"]["F_hz"] == pytest.approx(0.1)
    assert df.attrs["resolution"]["D"] == pytest.approx(0.01)
    assert df.attrs["resolution"]["S_n_per_m"] == 1.0


# -------------------------------------------------------------------------- columns
def test_duplicate_columns_are_a_clear_error(tmp_path):
    header = "Subject,Frequency,Decrement,Frequency\n"
    with pytest.raises(InputError, match=r"'Frequency' appears twice \(columns 2 and 4"):
        read_device_export(_export(tmp_path, ["S,15,1.1,16"], header=header))
    alias = "Subject,Frequency,Decrement,Operator,Rater\n"
    with pytest.raises(InputError, match="'Rater' and 'Operator' are the same column"):
        read_device_export(_export(tmp_path, ["S,15,1.1,A,B"], header=alias, name="a.csv"))


def test_tab_separated_utf16_export(tmp_path):
    text = "Subject\tFrequency\tDecrement\tExaminer\nS\t15.2\t1.1\tAnna\nS\t15.4\t1.2\tAnna\n"
    p = tmp_path / "t.txt"
    p.write_bytes(text.encode("utf-16"))
    df = read_device_export(p)
    assert list(df["F_hz"]) == [15.2, 15.4] and set(df["operator"]) == {"Anna"}


def test_messages_quote_a_short_excerpt_of_a_bad_cell(tmp_path):
    long = "x" * 200
    with pytest.raises(InputError) as err:
        read_device_export(_export(tmp_path, [f"{long},S,P,Left,Relaxed,15.1,300,1.1"]))
    assert "..." in str(err.value) and long not in str(err.value)
