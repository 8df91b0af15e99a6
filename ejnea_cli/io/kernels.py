"""The compiled kernels of the io layer: float64 tables as text (the shortest round-trip
digits in repr's layout), and the byte copies of MCAP message records.

numba compiles them (ahead of time, see `ejnea_cli.build`; `compiled` hands them
out).  Their Python API is `results.format_rows`, which writes each row of a (T, C)
table as pieces[0] v0 pieces[1] ... v(C-1) pieces[C], every value as Python's repr would.

Digits: Schubfach (R. Giulietti, "The Schubfach way to render doubles", 2020), following
the structure of A. Bolz's 64-bit implementation.  For the double v = c 2^q:

1. Rounding interval: its bounds and v itself in quarter units, cbl = 4c - 2 (- 1 when
   the lower neighbour is closer, c a power of two), cb = 4c, cbr = 4c + 2; the bounds
   are included when c is even (round-half-even reading).
2. Decimal exponent k = floor(log10(2^q)) (of 3/4 2^q when the lower neighbour is
   closer), and g ~ 10^-k 2^-r, a 128-bit over-approximation (table below, exact
   integers, one entry per k).
3. Scaling: vbl, vb, vbr = g (cbl, cb, cbr) 2^h / 2^127 rounded to odd (h = 0..3), from
   the top of the 192-bit products (64 x 64 -> 128 multiplications in LLVM's i128).
4. Selection: with s = vb // 4 the decimal candidates are 10 floor(s/10) or the next
   one up (one digit shorter: taken if exactly one lies in the interval), else s or s+1
   (taken if exactly one lies inside), else s rounded to nearest, ties to even.  All
   are evaluated, then one is selected (branches on random digits mispredict).
5. The trailing zeros of the chosen digits are removed.

The result is the shortest digit string inside the rounding interval and, among those,
the closest to v: the same digits as Python's repr (Gay's dtoa, mode 0).  Layout is
also Python's: with value = 0.d1...dn x 10^decpt, positional notation when
-4 < decpt <= 16, else d[.ddd]e+XX.

All integer arithmetic is kept in np.uint64 (significands) and int64 (exponents, counts):
in numba a uint64 mixed with an int64 is promoted to float64, which would lose bits.
Stores go through uint64 indices (no negative-index wraparound code), and the functions
that pass the output array on to others are inlined (inline="always") into the row
loop: as separate functions they would make reference-count calls on it for every value.
"""
from __future__ import annotations

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

_U0 = np.uint64(0)
_U1 = np.uint64(1)
_U2 = np.uint64(2)
_U4 = np.uint64(4)
_U10 = np.uint64(10)
_U40 = np.uint64(40)
_U100 = np.uint64(100)
_U10000 = np.uint64(10000)
_U1E8 = np.uint64(10 ** 8)
_U63 = np.uint64(63)
_EXP_SHIFT = np.uint64(52)
_EXP_MASK = np.uint64(0x7FF)
_FRAC_MASK = np.uint64((1 << 52) - 1)
_HIDDEN = np.uint64(1 << 52)
_POW10 = np.array([10 ** i for i in range(20)], dtype=np.uint64)
_DIGITS100 = np.frombuffer("".join(f"{i:02d}" for i in range(100)).encode(), np.uint8).copy()

_C0, _CDOT, _CMINUS, _CPLUS, _CE = (np.uint8(ord(c)) for c in "0.-+e")
_NAN = np.frombuffer(b"nan", np.uint8).copy()
_INF = np.frombuffer(b"inf", np.uint8).copy()

_G_K_MIN = -292   # the table holds 10^j for j = -292 .. 324, i.e. k = 292 .. -324
_G_K_MAX = 324


def _pow10_table():
    """Schubfach's g: for j = -292..324, g_j = floor(10^j / 2^r) + 1 with r chosen so that
    2^127 <= 10^j / 2^r < 2^128 (exact integers); returned as (high, low) 64-bit halves."""
    hi, lo = [], []
    for j in range(_G_K_MIN, _G_K_MAX + 1):
        if j >= 0:
            r = (10 ** j).bit_length() - 128
            beta = 10 ** j >> r if r >= 0 else 10 ** j << -r
        else:
            den = 10 ** -j
            r = -den.bit_length() - 127   # 2^(b-1) < den < 2^b
            beta = (1 << -r) // den
        assert 1 << 127 <= beta < (1 << 128) - 1
        g = beta + 1
        hi.append(g >> 64)
        lo.append(g & ((1 << 64) - 1))
    return np.array(hi, dtype=np.uint64), np.array(lo, dtype=np.uint64)


_G_HI, _G_LO = _pow10_table()


@intrinsic
def _wide_product(typingctx, a, b):
    """a*b of two uint64 in 128 bits, as (high, low) uint64 halves: LLVM emits the CPU's
    64 x 64 -> 128 multiplication."""
    def codegen(context, builder, signature, args):
        wide = ir.IntType(128)
        p = builder.mul(builder.zext(args[0], wide), builder.zext(args[1], wide))
        hi = builder.trunc(builder.lshr(p, ir.Constant(wide, 64)), ir.IntType(64))
        return context.make_tuple(builder, signature.return_type,
                                  (hi, builder.trunc(p, ir.IntType(64))))
    if a == types.uint64 and b == types.uint64:
        return types.UniTuple(types.uint64, 2)(types.uint64, types.uint64), codegen
    return None


@njit(cache=True)
def _mul_128(a, b):
    """The full 128-bit product a*b as (high, low) uint64."""
    return _wide_product(a, b)


@njit(cache=True)
def _round_to_odd(g_hi, g_lo, cp):
    """Step 3: floor(g cp / 2^127) (the low product's low half dropped), with the lowest
    bit set when anything nonzero was cut off."""
    x, _ = _mul_128(g_lo, cp)
    y_hi, y_lo = _mul_128(g_hi, cp)
    y_lo += x
    if y_lo < x:
        y_hi += _U1
    r = (y_hi << _U1) | (y_lo >> _U63)
    return r | _U1 if y_lo != _U0 else r


@njit(cache=True)
def _to_decimal(c, q, lower_closer):
    """Steps 1-4 for the positive double c 2^q: (digits, k) with value ~ digits x 10^k,
    digits the shortest (possibly with trailing zeros) closest to v in its interval."""
    if -52 <= q <= 0:   # integers below 2^53 are their own shortest digits
        f = c >> np.uint64(-q)
        if f << np.uint64(-q) == c:
            return f, np.int64(0)
    even = (c & _U1) == _U0
    cbl = _U4 * c - _U2 + (_U1 if lower_closer else _U0)
    cb = _U4 * c
    cbr = _U4 * c + _U2
    k = (q * 1262611 - (524031 if lower_closer else 0)) >> 22   # floor(log10(2^q or 3/4 2^q))
    h = np.uint64(q + ((-k * 1741647) >> 19))                    # q + floor(log2(10^-k)), 0..3
    g_hi, g_lo = _G_HI[-k - _G_K_MIN], _G_LO[-k - _G_K_MIN]
    vbl = _round_to_odd(g_hi, g_lo, cbl << h)
    vb = _round_to_odd(g_hi, g_lo, cb << h)
    vbr = _round_to_odd(g_hi, g_lo, cbr << h)
    lower = vbl if even else vbl + _U1
    upper = vbr if even else vbr - _U1
    s = vb >> _U2
    sp = s // _U10   # one digit shorter: u' = 10 sp, w' = 10 sp + 10 (at most one inside)
    up_inside = lower <= _U40 * sp
    wp_inside = _U40 * sp + _U40 <= upper
    u_inside = lower <= _U4 * s
    w_inside = _U4 * s + _U4 <= upper
    mid = _U4 * s + _U2
    round_up = (vb > mid) | ((vb == mid) & ((s & _U1) != _U0))
    up = w_inside if u_inside != w_inside else round_up
    shorter = (s >= _U10) & (up_inside != wp_inside)
    digits = sp + np.uint64(wp_inside) if shorter else s + np.uint64(up)
    return digits, k + np.int64(shorter)


@njit(cache=True)
def _shortest(bits):
    """Steps 1-5 for the finite nonzero double with IEEE bits `bits` (sign ignored):
    (digits, digit count, decpt) with |value| ~ 0.d1...dn x 10^decpt."""
    biased = (bits >> _EXP_SHIFT) & _EXP_MASK
    frac = bits & _FRAC_MASK
    if biased == _U0:   # subnormal
        digits, k = _to_decimal(frac, np.int64(-1074), False)
    else:
        digits, k = _to_decimal(frac | _HIDDEN, np.int64(biased) - 1075,
                                frac == _U0 and biased > _U1)
    while digits % _U10 == _U0:
        digits //= _U10
        k += 1
    n = 1
    for i in range(1, 17):   # digit count, without data-dependent branches
        n += np.int64(digits >= _POW10[i])
    return digits, n, n + k


@njit(cache=True)
def _put(out, pos, byte):
    """out[pos] = byte, indexed as uint64 so that no negative-index wraparound is compiled."""
    out[np.uint64(pos)] = byte


@njit(cache=True)
def _put_pair(out, pos, x):
    """Write the two digits of x < 100 at pos."""
    r = x << _U1
    _put(out, pos, _DIGITS100[r])
    _put(out, pos + 1, _DIGITS100[r + _U1])


@njit(cache=True)
def _put_8(out, pos, x):
    """Write the eight digits of x < 10^8 (with leading zeros) at pos, as four
    independent pairs."""
    hi = x // _U10000
    lo = x - hi * _U10000
    hh = hi // _U100
    lh = lo // _U100
    _put_pair(out, pos, hh)
    _put_pair(out, pos + 2, hi - hh * _U100)
    _put_pair(out, pos + 4, lh)
    _put_pair(out, pos + 6, lo - lh * _U100)


@njit(cache=True)
def _put_digits(out, end, x, n):
    """Write the n decimal digits of x (n <= 20) into out[end-n:end]: blocks of eight
    from the right, then pairs, then a single leading digit."""
    while n >= 8:
        q = x // _U1E8
        _put_8(out, end - 8, x - q * _U1E8)
        x = q
        end -= 8
        n -= 8
    while n >= 2:
        q = x // _U100
        _put_pair(out, end - 2, x - q * _U100)
        x = q
        end -= 2
        n -= 2
    if n == 1:
        _put(out, end - 1, _C0 + np.uint8(x))


@njit(cache=True)
def _put_zeros(out, pos, count):
    """Write `count` '0' characters at pos; return the position after them."""
    for j in range(pos, pos + count):
        _put(out, j, _C0)
    return pos + count


@njit(cache=True, inline="always")
def _layout_positional(out, pos, digits, n, decpt):
    """0.000ddd, dd.ddd or ddd000.0 (-4 < decpt <= 16); return the end position."""
    if decpt <= 0:
        _put(out, pos, _C0)
        _put(out, pos + 1, _CDOT)
        pos = _put_zeros(out, pos + 2, -decpt)
        _put_digits(out, pos + n, digits, n)
        return pos + n
    if decpt < n:   # digits one place to the right, then the integer part moved back
        _put_digits(out, pos + n + 1, digits, n)
        for j in range(pos, pos + decpt):
            _put(out, j, out[np.uint64(j + 1)])
        _put(out, pos + decpt, _CDOT)
        return pos + n + 1
    _put_digits(out, pos + n, digits, n)
    pos = _put_zeros(out, pos + n, decpt - n)
    _put(out, pos, _CDOT)
    _put(out, pos + 1, _C0)
    return pos + 2


@njit(cache=True, inline="always")
def _layout_exponent(out, pos, digits, n, decpt):
    """d[.ddd]e+XX / e-XX with at least two exponent digits; return the end position."""
    _put_digits(out, pos + n + 1, digits, n)   # one place to the right, then d moved back
    _put(out, pos, out[np.uint64(pos + 1)])
    if n > 1:
        _put(out, pos + 1, _CDOT)
        pos += n + 1
    else:
        pos += 1
    x = decpt - 1
    _put(out, pos, _CE)
    _put(out, pos + 1, _CMINUS if x < 0 else _CPLUS)
    e = np.uint64(abs(x))
    if e >= _U100:
        _put(out, pos + 2, _C0 + np.uint8(e // _U100))
        _put_pair(out, pos + 3, e % _U100)
        return pos + 5
    _put_pair(out, pos + 2, e)
    return pos + 4


@njit(cache=True)
def _put_bytes(out, pos, src, start, stop):
    """Copy src[start:stop] to out at pos; return the position after it."""
    for j in range(start, stop):
        _put(out, pos, src[np.uint64(j)])
        pos += 1
    return pos


@njit(cache=True)
def _put_non_finite(out, pos, bits):
    """Write "nan", "inf" or "-inf"; return the end position."""
    if bits & _FRAC_MASK != _U0:
        return _put_bytes(out, pos, _NAN, 0, 3)
    if bits >> _U63 != _U0:
        _put(out, pos, _CMINUS)
        pos += 1
    return _put_bytes(out, pos, _INF, 0, 3)


@njit(cache=True, inline="always")
def _put_value(out, pos, bits):
    """Write the double with IEEE bits `bits` at pos in repr layout; return the end
    position."""
    magnitude = bits & ~(_U1 << _U63)
    if magnitude >= _EXP_MASK << _EXP_SHIFT:
        return _put_non_finite(out, pos, bits)
    _put(out, pos, _CMINUS)   # kept for negative values only (no branch)
    pos += np.int64(bits >> _U63)
    if magnitude == _U0:
        _put(out, pos, _C0)
        _put(out, pos + 1, _CDOT)
        _put(out, pos + 2, _C0)
        return pos + 3
    digits, n, decpt = _shortest(magnitude)
    if -4 < decpt <= 16:
        return _layout_positional(out, pos, digits, n, decpt)
    return _layout_exponent(out, pos, digits, n, decpt)


@njit(cache=True)
def _put_row(out, pos, row, piece_bytes, piece_starts):
    """pieces[0] fmt(row[0]) pieces[1] ... fmt(row[C-1]) pieces[C] at pos; return the end."""
    C = row.shape[0]
    for c in range(C):
        pos = _put_bytes(out, pos, piece_bytes, piece_starts[c], piece_starts[c + 1])
        pos = _put_value(out, pos, row[c])
    return _put_bytes(out, pos, piece_bytes, piece_starts[C], piece_starts[C + 1])


@njit(cache=True, nogil=True)
def format_kernel(bits, piece_bytes, piece_starts, buf, ends):
    """The rows back to back into buf (room for the longest text: MAX_VALUE_CHARS a
    value), ends[r] the end of row r.  Releases the GIL: threads format parts of a table
    at once."""
    pos = 0
    for r in range(bits.shape[0]):
        pos = _put_row(buf, pos, bits[r], piece_bytes, piece_starts)
        ends[r] = pos


# ---- MCAP message records ------------------------------------------------------------

@njit(cache=True, nogil=True)
def scatter_records(out, out_starts, headers, buf, starts, ends):
    """Write record k to out[out_starts[k]:out_starts[k + 1]]: header k, then the payload
    buf[starts[k]:ends[k]]. (Byte loops over separate views: LLVM turns them into block
    copies.)"""
    width = headers.shape[1]
    for k in range(len(starts)):
        record = out[out_starts[k]:out_starts[k + 1]]
        head = headers[k]
        for i in range(width):
            record[i] = head[i]
        payload = record[width:]
        src = buf[starts[k]:ends[k]]
        for i in range(len(src)):
            payload[i] = src[i]
