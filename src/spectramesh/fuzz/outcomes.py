"""What one fuzz case can end as: :class:`CaseResult`, and the signature that tells
outcomes apart (the exception class, the section and the message without its numbers).
"""

from __future__ import annotations

import re
from dataclasses import dataclass


class CaseTimeout(BaseException):
    """Raised by the (CPU-time) interval timer when a case runs past its time bound."""


@dataclass
class CaseResult:
    """What one case did: ``outcome`` is ``"ok"``, a FormatError subclass's name, or
    ``"FAIL"`` (with the traceback in ``detail``); ``deep`` when it got past the
    container into the payload decoders."""

    outcome: str
    signature: str
    seconds: float
    detail: str = ""
    warned: tuple[str, ...] = ()
    deep: bool = False


#: Numbers in a message, replaced by ``#`` in an outcome's signature.
NUMBERS = re.compile(r"-?\d+(\.\d+)?(e[-+]?\d+)?")


def is_deep(exc: BaseException) -> bool:
    """Whether a FormatError comes from a payload decoder (not from the container)."""
    sec = getattr(exc, "section", None)
    return bool(sec) and sec != "header" and "(#" not in sec and not sec.startswith(
        "section #")


def signature(exc: BaseException) -> str:
    """The outcome of a refusal: its class, section and message without numbers."""
    msg = NUMBERS.sub("#", str(exc))[:120]
    return f"{type(exc).__name__}|{getattr(exc, 'section', None)}|{msg}"


__all__ = ["NUMBERS", "CaseResult", "CaseTimeout", "is_deep", "signature"]
