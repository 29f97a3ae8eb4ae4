# Copyright 2026 The dcmotor_observer authors
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

"""CSV text of float columns, vectorised: byte for byte what ``'%.10g' % x`` gives.

``stamp_ns`` as an integer (:func:`format_int`), the other columns as C's ``'%.10g'``
(10 significant digits, trailing zeros dropped, exponent form below 1e-4 and from
1e10; ``nan``, ``inf``, ``-0``: :func:`format_g10`), rows joined by :func:`csv_rows`.
"""

from typing import List, Optional, Tuple

import numpy as np


_PAD = 0  # a byte that no formatted number holds: removed when the rows are joined
_P10 = 10.0 ** np.arange(23)  # exact in float64
_I10 = 10 ** np.arange(19, dtype=np.int64)


def _ascii_words(count: int, digits: int) -> np.ndarray:
    """Return uint32 words holding the ASCII digits of 0..count-1 (zero-padded, in order)."""
    v = np.arange(count)
    b = np.zeros((count, 4), dtype=np.uint8)
    for i in range(digits):
        b[:, i] = v // 10 ** (digits - 1 - i) % 10 + 48
    return b.view(np.uint32).reshape(-1)


def _trailing_zeros(count: int, digits: int) -> np.ndarray:
    v = np.arange(count)
    tz = np.zeros(count, dtype=np.int64)
    for j in range(1, digits + 1):
        tz += v % 10 ** j == 0
    return tz


_W4, _W2 = _ascii_words(10_000, 4), _ascii_words(100, 2)
_TZ4, _TZ2 = _trailing_zeros(10_000, 4), _trailing_zeros(100, 2)
_WORDS = 10  # uint32 words per formatted float (40 bytes, most of them 0)


def _byte(value: int, at: int) -> int:
    return value << (8 * at)


def _g10_tables():
    """Return, per layout key, the digit masks and constant words of format_g10's layout.

    A number's words: 0 [separator slot, sign, '0' of 0.xxx]; 1-3 the digits 0-3, 4-7,
    8-9 as integer part; 4 ['.', up to 3 zeros of 0.000xxx]; 5-7 the same digits as the
    fraction; 8-9 the exponent (e+dd, e-ddd). The masks keep, per key, the integer digits
    and the fraction digits (trailing zeros dropped). Keys: (e + 4) * 10 + s - 1 for
    fixed notation (exponent e in -4..9, s significant digits), 140 + s - 1 exponent
    notation.
    """
    masks = np.zeros((150, 6, 4), dtype=np.uint8)
    const0 = np.zeros(150, dtype=np.uint32)
    const4 = np.zeros(150, dtype=np.uint32)
    for key in range(150):
        s = key % 10 + 1
        if key < 140:
            e = key // 10 - 4
            whole = range(e + 1) if e >= 0 else ()
            frac = range(max(e + 1, 0), s)
            dot = e < 0 or s > e + 1
            if e < 0:
                const0[key] = _byte(ord('0'), 2)
                const4[key] = sum(_byte(ord('0'), 1 + i) for i in range(-e - 1))
        else:
            whole, frac, dot = range(1), range(1, s), s > 1
        for j in whole:
            masks[key, j // 4, j % 4] = 0xFF
        for j in frac:
            masks[key, 3 + j // 4, j % 4] = 0xFF
        if dot:
            const4[key] |= ord('.')
    return masks.view(np.uint32).reshape(150, 6), const0, const4


_MASKS, _CONST0, _CONST4 = _g10_tables()


def _int_masks() -> np.ndarray:
    """Return, per number of digits 1..20, the masks of 5 words of 4 digits (no leading 0s)."""
    m = np.zeros((21, 5, 4), dtype=np.uint8)
    for width in range(1, 21):
        for j in range(20 - width, 20):
            m[width, j // 4, j % 4] = 0xFF
    return m.view(np.uint32).reshape(21, 5)


_INT_MASKS = _int_masks()


def _scale(a: np.ndarray, e: np.ndarray) -> np.ndarray:
    """Return a * 10**(9 - e), one correctly rounded operation by an exact power of ten."""
    k = 9 - e
    p = _P10[np.minimum(np.abs(k), 22)]
    return np.where(k >= 0, a * p, a / p)


def _put(out8: np.ndarray, rows: np.ndarray, text: bytes) -> None:
    """Write a text into rows of a field (from its byte 1; byte 0 is the separator's)."""
    out8[rows, 1:] = _PAD
    out8[rows, 1:1 + len(text)] = np.frombuffer(text, dtype=np.uint8)


def _decimal(a: np.ndarray, regular: np.ndarray) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return (exponent e, the 10 digits as an integer, which values they are exact for).

    Of the magnitudes ``a``: the digits are a * 10**(9 - e), rounded to nearest. A value
    whose scaled fraction lies within 1e-5 of one half, or whose exponent is beyond +-22
    of the digits, is not ``ok`` (format_g10 formats it by Python's own '%.10g'), nor is
    0, inf or nan.
    """
    with np.errstate(all='ignore'):
        e = np.floor(np.log10(np.where(regular, a, 1.0))).astype(np.int64)
        scaled = _scale(a, e)
        for _ in range(2):  # log10 may be one off near powers of ten
            off = (scaled < 999_999_999.5) | (scaled >= 9_999_999_999.5)
            if not off.any():
                break
            i = np.flatnonzero(off)
            e[i] += (scaled[i] >= 9_999_999_999.5).astype(np.int64) * 2 - 1
            scaled[i] = _scale(a[i], e[i])
        frac = scaled - np.floor(scaled)
    ok = regular & (np.abs(e - 9) <= 22) & (np.abs(frac - 0.5) > 1e-5) & \
        (scaled >= 999_999_999.5) & (scaled < 9_999_999_999.5)
    d = np.where(ok, np.floor(scaled + 0.5), 1e9).astype(np.int64)
    return e, d, ok


def _put_digits(out: np.ndarray, x: np.ndarray, e: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Write sign, digits and '.' into words 0-7 by the layout of each; return ``fixed``.

    ``fixed``: which values take fixed notation (exponent -4 .. 9); the others' exponents
    are written by :func:`_put_exponents`.
    """
    g1, rest = np.divmod(d, 1_000_000)
    g2, g3 = np.divmod(rest, 100)
    tz = np.where(g3 != 0, _TZ2[g3], np.where(g2 != 0, 2 + _TZ4[g2], 6 + _TZ4[g1]))
    fixed = (e >= -4) & (e <= 9)
    key = np.where(fixed, (np.clip(e, -4, 9) + 4) * 10, 140) + (9 - tz)
    w1, w2, w3 = _W4[g1], _W4[g2], _W2[g3]
    m = _MASKS[key]
    out[:, 0] = _CONST0[key] | (np.signbit(x) * np.uint32(_byte(ord('-'), 1)))
    out[:, 1] = w1 & m[:, 0]
    out[:, 2] = w2 & m[:, 1]
    out[:, 3] = w3 & m[:, 2]
    out[:, 4] = _CONST4[key]
    out[:, 5] = w1 & m[:, 3]
    out[:, 6] = w2 & m[:, 4]
    out[:, 7] = w3 & m[:, 5]
    out[:, 8:] = 0
    return fixed


def _put_exponents(out: np.ndarray, e: np.ndarray, expo: np.ndarray) -> None:
    """Write the exponent (e+dd, e-dd, e+ddd) into words 8-9 of the rows ``expo`` holds."""
    if expo.any():
        r = np.flatnonzero(expo)
        ae = np.abs(e[r])
        sign = np.where(e[r] < 0, ord('-'), ord('+'))
        three = ae >= 100
        h, t, u = ae // 100 % 10 + 48, ae // 10 % 10 + 48, ae % 10 + 48
        out[r, 8] = (ord('e') | (sign << 8) | (np.where(three, h, t) << 16) |
                     (np.where(three, t, u) << 24)).astype(np.uint32)
        out[r, 9] = np.where(three, u, 0).astype(np.uint32)


def _put_others(out8: np.ndarray, x: np.ndarray, a: np.ndarray, regular: np.ndarray,
                ok: np.ndarray) -> None:
    """Write nan, inf, -inf, 0, -0 and the values left to Python's '%.10g' as text."""
    _put(out8, np.flatnonzero(np.isnan(x)), b'nan')
    _put(out8, np.flatnonzero(x == np.inf), b'inf')
    _put(out8, np.flatnonzero(x == -np.inf), b'-inf')
    _put(out8, np.flatnonzero((a == 0) & ~np.signbit(x)), b'0')
    _put(out8, np.flatnonzero((a == 0) & np.signbit(x)), b'-0')
    for i in np.flatnonzero(regular & ~ok).tolist():
        _put(out8, np.array([i]), ('%.10g' % float(x[i])).encode('ascii'))


def format_g10(x, out: Optional[np.ndarray] = None) -> np.ndarray:
    """Return ``'%.10g' % v`` of each value as (n, 40) bytes, with 0 bytes to be dropped.

    Vectorised: the 10 significant digits from one correctly rounded scaling by an exact
    power of ten (the scaled value is then within 1e-6 of the exact one), rounded to
    nearest as C's printf rounds the exact binary value; a value whose scaled fraction
    lies within 1e-5 of one half, or whose exponent is beyond +-22 of the digits, is
    formatted by Python's own '%.10g'. The characters sit in fixed slots (4-digit ASCII
    words, masked per layout: fixed notation from 1e-4 up to 1e10, else exponent
    notation, trailing zeros dropped); byte 0 is left 0 for a separator. Equal to
    '%.10g' byte for byte once the 0 bytes are removed (hypothesis test in
    test_replay_fast). ``out``: (n, 10) uint32 words (a view into a row buffer).
    """
    x = np.asarray(x, dtype=float).reshape(-1)
    n = len(x)
    if out is None:
        out = np.zeros((n, _WORDS), dtype=np.uint32)
    out8 = out.view(np.uint8)
    if not n:
        return out8
    a = np.abs(x)
    regular = np.isfinite(x) & (a != 0)
    e, d, ok = _decimal(a, regular)
    fixed = _put_digits(out, x, e, d)
    _put_exponents(out, e, ok & ~fixed)
    if not ok.all():
        _put_others(out8, x, a, regular, ok)
    return out8


def format_int(v, out: Optional[np.ndarray] = None) -> np.ndarray:
    """Return ``'%d' % i`` of each int64 as (n, 24) bytes, with 0 bytes to be dropped.

    ``out``: (n, 6) uint32 words to write into (byte 0 is left 0 for a separator).
    """
    v = np.asarray(v, dtype=np.int64).reshape(-1)
    n = len(v)
    if out is None:
        out = np.zeros((n, 6), dtype=np.uint32)
    out8 = out.view(np.uint8)
    if not n:
        return out8
    plain = v > np.iinfo(np.int64).min
    a = np.abs(np.where(plain, v, 0))
    width = np.maximum(np.searchsorted(_I10, a, side='right'), 1)  # digits of a
    m = _INT_MASKS[width]
    out[:, 0] = (v < 0) * np.uint32(_byte(ord('-'), 1))
    rest = a
    for j, p in enumerate((10 ** 16, 10 ** 12, 10 ** 8, 10 ** 4, 1)):
        g, rest = np.divmod(rest, p)
        out[:, 1 + j] = _W4[g] & m[:, j]
    for i in np.flatnonzero(~plain).tolist():
        _put(out8, np.array([i]), str(int(v[i])).encode('ascii'))
    return out8


def csv_rows(stamps: np.ndarray, columns: List[np.ndarray]) -> bytes:
    """Return the CSV rows, one line per stamp: the stamp as '%d', the columns as '%.10g'."""
    n = len(stamps)
    if not n:
        return b''
    pieces = [format_int(stamps).view(np.uint32)]
    for c in columns:  # each field in an array of its own (contiguous), then one join
        words = format_g10(c).view(np.uint32)
        words[:, 0] |= np.uint32(ord(','))
        pieces.append(words)
    pieces.append(np.full((n, 1), ord('\n'), dtype=np.uint32))
    return np.hstack(pieces).tobytes().translate(None, b'\x00')
