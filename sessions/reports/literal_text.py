"""User text in figures is text: never parsed as matplotlib's math markup.

A note, a protocol or a population name written as ``$\\foo$`` made a report fail, and
"price $5 and $6" printed as "price 5and6" on a report meant to be signed: matplotlib
reads text between dollar signs as math unless told not to. Every function that builds
a figure showing user text is decorated with :func:`literal_text`: the texts it creates
are literal (``text.parse_math`` off while it runs).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import ParamSpec, TypeVar

import matplotlib as mpl

P = ParamSpec("P")
R = TypeVar("R")


def literal_text(build: Callable[P, R]) -> Callable[P, R]:
    """``build``, with every matplotlib text it creates taken literally."""

    @functools.wraps(build)
    def literal(*args: P.args, **kwargs: P.kwargs) -> R:
        with mpl.rc_context({"text.parse_math": False}):
            return build(*args, **kwargs)

    return literal
