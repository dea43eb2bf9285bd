"""How messages write numbers: `format_number`, compact where the digits would not help.

`format_input` writes any value a user gave (a number, or the text of an option) the same way:
an integer's text of more than `EXACT_DIGITS` digits as ``1e+300``, other text quoted and cut
to 80 characters.

An integer of more than `EXACT_DIGITS` digits (a step count from a budget of 1e300 s, a seed of
a few hundred digits) is written like a float, ``1e+300``, never as its hundreds of digits;
integers of up to 20 digits (every 64-bit one) keep all of them. Floats are written as Python
(and TOML) writes them: the shortest repr that reads back, ``nan``, ``inf``.
"""

from __future__ import annotations

import math
import re

__all__ = ["EXACT_DIGITS", "counted", "format_input", "format_number"]

EXACT_DIGITS = 20
"""Integers with at most this many digits are written exactly (2**64 has 20)."""


def format_number(value: int | float) -> str:
    """A number as messages write it: ``repr``, or ``1e+300`` for an integer over 20 digits.

    Parameters
    ----------
    value : int or float
        The number (a bool is written as an int, ``True`` -> ``1``).

    Returns
    -------
    str
        ``repr(value)`` for floats and integers of at most `EXACT_DIGITS` digits; otherwise the
        integer's shortest float repr (``1e+300``), or for one beyond the float range its first
        17 significant digits and its exponent (``1.0000000000000000e+400``).
    """
    if isinstance(value, float):
        return repr(value)
    n = int(value)
    if abs(n) < 10**EXACT_DIGITS:
        return repr(n)
    try:
        return repr(float(n))
    except OverflowError:  # beyond 1.8e308; str() would refuse one of over 4300 digits
        exponent = int(math.log10(abs(n)))
        lead = abs(n) // 10 ** (exponent - 16)  # the first 17 digits (log10 may be 1 off)
        while lead >= 10**17:
            exponent, lead = exponent + 1, lead // 10
        while lead < 10**16:
            exponent, lead = exponent - 1, abs(n) // 10 ** (exponent - 17)
        digits = str(lead)
        return f"{'-' if n < 0 else ''}{digits[0]}.{digits[1:]}e+{exponent}"


def counted(n: int, noun: str) -> str:
    """``n`` and ``noun``, plural but for one: ``1 scenario``, ``4 seeds`` (`format_number`)."""
    return f"{format_number(n)} {noun}" + ("" if n == 1 else "s")


_INTEGER_TEXT = re.compile(r"\s*([+-]?)0*([0-9]+)\s*")


def format_input(value: object, limit: int = 80) -> str:
    """A value a user gave, as messages echo it: numbers by `format_number`, text quoted.

    Parameters
    ----------
    value : object
        A number, or the text of an option (``--episodes 1000...``): text that is an integer
        of more than `EXACT_DIGITS` digits is written as the number (``1e+300``), any other
        text as its ``repr``, cut to ``limit`` characters with ``...``.
    limit : int
        The most characters of the text written.

    Returns
    -------
    str
        The value on one line.
    """
    if isinstance(value, int | float) and not isinstance(value, bool):
        return format_number(value)
    if isinstance(value, str):
        match = _INTEGER_TEXT.fullmatch(value)
        if match and len(match.group(2)) > EXACT_DIGITS:
            sign, digits = match.groups()
            exponent = len(digits) - 1
            if exponent < 308:
                return repr(float(sign + digits))
            return f"{'-' if sign == '-' else ''}{digits[0]}.{digits[1:17]}e+{exponent}"
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."
