"""The compiled float formatter (io.kernels) against Python's float() and repr()."""
import json

import numpy as np
import pytest

from ejnea_cli.io import kernels as textfmt, results as outputs
from ejnea_cli.io.results import format_bytes, format_float, format_rows

BOUNDARY = [0.0, -0.0, 5e-324, 2.2250738585072014e-308, 2.225073858507201e-308,
            1.7976931348623157e+308, 1e-4, 1e-5, 9.999999999999999e-05, 1e15, 1e16,
            9999999999999998.0, 123456789012345680.0, 0.1, 0.3, 2 / 3]


def _samples():
    """Named float64 sample sets: random bit patterns, wide-range normals, integers,
    powers of two and ten with their neighbours, the boundary values."""
    rng = np.random.default_rng(20240601)
    bits = rng.integers(0, 2 ** 64, 200_000, dtype=np.uint64, endpoint=False).view(np.float64)
    ints = np.concatenate([np.arange(-1000, 1001), rng.integers(-2 ** 53, 2 ** 53, 20_000),
                           rng.integers(-10 ** 18, 10 ** 18, 5_000)]).astype(np.float64)
    pow2 = np.ldexp(1.0, np.arange(-1074, 1024))
    pow10 = np.array([float(f"1e{k}") for k in range(-323, 309)])
    powers = np.concatenate([pow2, pow10])
    wide = rng.normal(size=50_000) * 10.0 ** rng.uniform(-300, 300, 50_000)
    return {
        "random bits": bits[np.isfinite(bits)],
        "normal x 10^u(-300, 300)": wide,
        "integers": ints,
        "powers of 2 and 10": powers,
        "neighbours of powers": np.concatenate([np.nextafter(powers, 0.0),
                                                np.nextafter(powers, np.inf)]),
        "boundary": np.array(BOUNDARY),
    }


SAMPLES = _samples()


@pytest.fixture(scope="module")
def texts():
    """Every sample set formatted one value per line: {name: list of str}."""
    out = {}
    for name, values in SAMPLES.items():
        buf, _ = format_rows(values[:, None], (b"", b"\n"))
        out[name] = buf.tobytes().decode("ascii").split("\n")[:-1]
    return out


def _significant_digits(text):
    """Number of significant digits of a decimal text such as '-1.25e-05' or '100.0'."""
    mantissa = text.lstrip("-").split("e")[0].replace(".", "")
    return len(mantissa.strip("0")) or 1


def test_pow10_table_is_exact():
    """g_j = floor(10^j / 2^r) + 1 with r = floor(log2(10^j)) - 127, checked with exact
    integers, and against published values of the Schubfach table."""
    for i, j in enumerate(range(-292, 325)):
        g = (int(textfmt._G_HI[i]) << 64) | int(textfmt._G_LO[i])
        assert 1 << 127 < g < 1 << 128
        if j >= 0:
            r = (10 ** j).bit_length() - 1 - 127
            num, den = 10 ** j << max(-r, 0), 1 << max(r, 0)
        else:   # 10^-j is not a power of two: floor(log2(10^j)) = -bit_length(10^-j)
            r = -(10 ** -j).bit_length() - 127
            num, den = 1 << -r, 10 ** -j
        assert (g - 1) * den <= num < g * den
    published = {-292: 0xFF77B1FCBEBCDC4F_25E8E89C13BB0F7B,
                 -268: 0xD3515C2831559A83_0D5A5B44CA873E04,
                 -1: 0xCCCCCCCCCCCCCCCC_CCCCCCCCCCCCCCCD,
                 324: 0x9E19DB92B4E31BA9_6C07A2C26A8346D2}
    for j, g in published.items():
        assert (int(textfmt._G_HI[j + 292]) << 64) | int(textfmt._G_LO[j + 292]) == g


def test_integer_core():
    """The 128-bit products against Python integers, and the numba typing: significands
    stay uint64 (a uint64 mixed with an int64 would be promoted to float64 and lose bits)."""
    rng = np.random.default_rng(5)
    a, b, c = (int(v) for v in rng.integers(0, 2 ** 64, 3, dtype=np.uint64, endpoint=False))
    hi, lo = textfmt._mul_128(np.uint64(a), np.uint64(b))
    assert (int(hi) << 64) | int(lo) == a * b
    y = a * (c >> 6) + ((b * (c >> 6)) >> 64)   # g = a 2^64 + b times cp = c >> 6
    expected = (y >> 63) | (y % (1 << 64) != 0)
    assert int(textfmt._round_to_odd(np.uint64(a), np.uint64(b), np.uint64(c >> 6))) == expected
    third = np.float64(1 / 3).view(np.uint64)
    digits, n, decpt = textfmt._shortest(np.uint64(third))
    assert (int(digits), n, decpt) == (3333333333333333, 16, 0)
    assert textfmt._to_decimal(np.uint64(1 << 52), np.int64(-52), False) == (1, 0)   # 1.0
    for fn in (textfmt._mul_128, textfmt._round_to_odd, textfmt._to_decimal, textfmt._shortest):
        assert fn.nopython_signatures
        for sig in fn.nopython_signatures:
            assert "float" not in str(sig), (fn.__name__, sig)


@pytest.mark.parametrize("name", list(SAMPLES))
def test_round_trip_bitwise(name, texts):
    values = SAMPLES[name]
    back = np.array([float(t) for t in texts[name]])
    np.testing.assert_array_equal(back.view(np.uint64), values.view(np.uint64))


def test_boundary_values_equal_repr(texts):
    assert texts["boundary"] == [repr(v) for v in BOUNDARY]
    assert texts["boundary"][:3] == ["0.0", "-0.0", "5e-324"]


@pytest.mark.parametrize("name", list(SAMPLES))
def test_repr_equality_fraction(name, texts):
    """At least 99 % equal to repr; any other output still round-trips (checked above)
    with at most 17 significant digits."""
    reprs = [repr(v) for v in SAMPLES[name].tolist()]
    same = np.array([a == b for a, b in zip(texts[name], reprs)])
    assert same.mean() >= 0.99
    assert all(_significant_digits(t) <= 17 for t, s in zip(texts[name], same) if not s)


@pytest.mark.parametrize("name", list(SAMPLES))
def test_schubfach_equals_repr_everywhere(name, texts):
    """Schubfach's digits are always the shortest, closest to the value: exactly repr."""
    assert texts[name] == [repr(v) for v in SAMPLES[name].tolist()]


def test_layout_examples():
    cases = {1.0: "1.0", 100.0: "100.0", 1e-4: "0.0001", 123.456: "123.456", 1e-5: "1e-05",
             1e16: "1e+16", 1.2345678901234568e+17: "1.2345678901234568e+17",
             1.7976931348623157e+308: "1.7976931348623157e+308", -2.5e-300: "-2.5e-300",
             1e100: "1e+100", 0.5: "0.5", -0.0: "-0.0"}
    for value, text in cases.items():
        assert format_float(value) == text


def test_non_finite():
    texts = [format_float(v) for v in (np.nan, -np.nan, np.inf, -np.inf)]
    assert texts == ["nan", "nan", "inf", "-inf"]


def _random_table(rng, T, C):
    """Values of mixed magnitudes and signs, with zeros, -0.0 and integers mixed in."""
    table = rng.normal(size=(T, C)) * 10.0 ** rng.integers(-12, 20, (T, C))
    table[rng.random((T, C)) < 0.1] = 0.0
    table[rng.random((T, C)) < 0.05] = -0.0
    ints = rng.random((T, C)) < 0.1
    table[ints] = rng.integers(-1000, 1000, ints.sum())
    return table


def _python_rows(table, pieces):
    """The reference: pieces and repr() joined row by row, in Python."""
    rows = []
    for row in table.tolist():
        parts = [pieces[0]]
        for value, piece in zip(row, pieces[1:]):
            parts += [repr(value).encode(), piece]
        rows.append(b"".join(parts))
    return rows


def _check_rows(table, pieces):
    buf, ends = format_rows(table, pieces)
    expected = _python_rows(table, pieces)
    assert buf.dtype == np.uint8 and ends.dtype == np.int64 and ends.shape == (table.shape[0],)
    assert len(buf) == (ends[-1] if len(ends) else 0)
    starts = np.concatenate([[0], ends[:-1]]).astype(np.int64)
    assert [buf[a:b].tobytes() for a, b in zip(starts, ends)] == expected
    assert format_bytes(table, pieces) == b"".join(expected)
    return buf, ends


def test_csv_rows():
    rng = np.random.default_rng(1)
    for T, C in [(40, 7), (3, 1), (17, 30)]:
        _check_rows(_random_table(rng, T, C), [b""] + [b","] * (C - 1) + [b"\n"])


def _json_pieces(n):
    """'{"t":' t ',"q":[' q1 ',' ... '],"x":[' x1 ... ']}' for n joints."""
    return ([b'{"t":', b',"q":['] + [b","] * (n - 1) + [b'],"x":['] + [b","] * (n - 1)
            + [b"]}\n"])


def test_json_rows_parse_back():
    rng = np.random.default_rng(2)
    n = 4
    table = _random_table(rng, 25, 1 + 2 * n)
    buf, _ = _check_rows(table, _json_pieces(n))
    for row, line in zip(table, buf.tobytes().decode().splitlines()):
        record = json.loads(line)
        back = np.array([record["t"]] + record["q"] + record["x"])
        np.testing.assert_array_equal(back.view(np.uint64), row.view(np.uint64))


def test_empty_and_tiny_tables():
    buf, ends = format_rows(np.empty((0, 3)), [b"", b",", b",", b"\n"])
    assert buf.shape == (0,) and ends.shape == (0,)
    assert format_bytes(np.empty((3, 0)), [b"row\n"]) == b"row\n" * 3
    buf, ends = format_rows(np.empty((2, 0)), [b""])
    assert len(buf) == 0 and ends.tolist() == [0, 0]
    assert format_bytes([[0.25]], [b"[", b"]"]) == b"[0.25]"
    _check_rows(np.array([[1e-7]]), [b"", b"\n"])


def test_non_contiguous_input_and_str_pieces():
    rng = np.random.default_rng(3)
    table = _random_table(rng, 30, 9)
    pieces = [b"", b";", b";", b"\n"]
    for view in (table[:, 2:5], table[::3, ::3], np.asfortranarray(table)[:, :3]):
        assert format_bytes(view, pieces) == b"".join(_python_rows(view, pieces))
    assert format_bytes(table[:, :3], ["", ";", ";", "\n"]) == format_bytes(table[:, :3], pieces)


def test_blocks_of_rows(monkeypatch):
    """Rows formatted in several blocks, and tables split over several compiled calls,
    give the same result."""
    rng = np.random.default_rng(4)
    table = _random_table(rng, 101, 5)
    pieces = [b""] + [b","] * 4 + [b"\n"]
    whole = format_rows(table, pieces)
    for name in ("_BLOCK_BYTES", "_CALL_BYTES"):
        with monkeypatch.context() as patch:
            patch.setattr(outputs, name, 1000)
            split = format_rows(table, pieces)
        np.testing.assert_array_equal(split[0], whole[0])
        np.testing.assert_array_equal(split[1], whole[1])


def test_bad_arguments():
    with pytest.raises(ValueError, match="pieces"):
        format_rows(np.zeros((2, 3)), [b"", b","])
    with pytest.raises(ValueError, match="2-D"):
        format_rows(np.zeros(3), [b"", b"\n"])
