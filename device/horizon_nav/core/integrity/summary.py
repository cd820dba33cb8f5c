"""A fix's integrity object (`Integrity.to_json`, the ``integrity`` key of the locate JSON and
result.json) in one line for people: `horizon-nav locate`, the demo and the ground station's
log print it."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any


def integrity_line(integrity: Mapping[str, Any] | None) -> str | None:
    """The fix's integrity in one line for people (``integrity: ok, HPL 23.4 m``; ambiguous
    adds the hypotheses and the reason, a fault the residual test and the reason, any the share
    of the horizon near ground hid); None when
    the result has none (not computed)."""
    if integrity is None:
        return None
    status = str(integrity.get("status") or "unknown")
    hpl = integrity.get("hpl_m")
    parts = [f"integrity: {status}"]
    if status != "fault" or hpl is not None:
        parts.append("HPL unbounded" if hpl is None else f"HPL {float(hpl):.1f} m")
    hidden = float(integrity.get("hidden_fraction") or 0.0)
    if hidden > 0.0:  # the fix rests on the rest of the horizon
        parts.append(f"{100.0 * hidden:.0f} % of the horizon hidden by near ground")
    n = len(integrity.get("hypotheses") or [])
    if status == "ambiguous":
        parts.append(f"{n} hypotheses")
    stat, threshold = integrity.get("test_statistic"), integrity.get("threshold")
    if status == "fault" and stat is not None and threshold is not None:
        op = ">" if float(stat) > float(threshold) else "<="
        parts.append(f"residual test {float(stat):.1f} {op} {float(threshold):.1f} "
                     f"({int(integrity.get('dof') or 0)} dof)")  # fmt: skip
    line = ", ".join(parts)
    reason = integrity.get("reason")
    return f"{line}: {reason}" if reason else line
