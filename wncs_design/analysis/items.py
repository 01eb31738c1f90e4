"""One judged item of `wncs check` (``check``, ``loop_check``, ``check_output`` share it)."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any


@dataclass
class CheckItem:
    """One judged margin: ``name``, pass/fail, the value, its limit and the baseline's value."""

    name: str
    ok: bool
    value: Any
    limit: Any = None
    baseline: Any = None
    message: str = ""
    kind: str = "threshold"  # "threshold" | "baseline" | "info"

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)
