"""Compare one press located on x86-64 and on aarch64 (`make check-aarch64`).

    python device/aarch64/compare.py X86.json AARCH64.json [--bench BENCHMARKS.md --note TEXT]

The two `horizon-nav locate --json` results of the same bundle must agree within the
tolerances below: the architectures differ in the last bits of libm and of fused
multiply-adds; a fit that converges ends at the same place to well under a centimetre.
Exit 0 when they agree, 1 (with what differs) when not.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

TOL_HORIZONTAL_M = 0.05
TOL_HEIGHT_M = 0.05
TOL_RELATIVE = 0.02  # covariance trace, HPL


def _load(path: str) -> dict[str, Any]:
    import json

    try:
        out: dict[str, Any] = json.loads(Path(path).read_text())
    except (OSError, ValueError) as exc:
        raise SystemExit(f"compare: cannot read {path}: {exc}") from exc
    return out


def _sigma_h(r: dict[str, Any]) -> float:
    C = r["covariance_enu_m2"]
    return math.sqrt(max(C[0][0] + C[1][1], 0.0))


def compare(x86: dict[str, Any], a64: dict[str, Any]) -> tuple[list[str], list[str]]:
    """(rows of the comparison, the failures)."""
    rows: list[str] = []
    bad: list[str] = []
    if not (x86.get("ok") and a64.get("ok")):
        bad.append(f"ok: x86 {x86.get('ok')} ({x86.get('reason')}), aarch64 {a64.get('ok')} "
                   f"({a64.get('reason')})")  # fmt: skip
        return rows, bad
    px, pa = x86["position_body_m"], a64["position_body_m"]
    d = [b - a for a, b in zip(px, pa, strict=True)]
    n = math.sqrt(sum(v * v for v in px))
    up = [v / n for v in px]
    along = sum(u * v for u, v in zip(up, d, strict=True))
    dh = math.sqrt(max(sum(v * v for v in d) - along * along, 0.0))
    tol_h = TOL_HORIZONTAL_M
    rows.append(f"horizontal difference {dh * 1e3:.2f} mm (tolerance {tol_h * 1e3:.0f} mm)")
    if dh > tol_h:
        bad.append(f"the fixes are {dh:.3f} m apart (> {tol_h:.3f} m)")
    dz = abs(along)
    rows.append(f"height difference {dz * 1e3:.2f} mm (tolerance {TOL_HEIGHT_M * 1e3:.0f} mm)")
    if dz > TOL_HEIGHT_M:
        bad.append(f"the heights differ by {dz:.3f} m (> {TOL_HEIGHT_M} m)")
    hpl = [(r.get("integrity") or {}).get("hpl_m") for r in (x86, a64)]
    for name, a, b in (("horizontal sigma", _sigma_h(x86), _sigma_h(a64)), ("HPL", *hpl)):
        if a is None or b is None:
            continue
        rel = abs(b - a) / max(abs(a), 1e-9)
        rows.append(f"{name} {a:.3f} / {b:.3f} m (relative difference {rel:.2e})")
        if rel > TOL_RELATIVE:
            bad.append(f"{name} differs by {100 * rel:.1f} % (> {100 * TOL_RELATIVE:.0f} %)")
    sx, sa = (x86.get("integrity") or {}).get("status"), (a64.get("integrity") or {}).get("status")
    rows.append(f"integrity {sx} / {sa}")
    if sx != sa:
        bad.append(f"integrity status {sx} on x86, {sa} on aarch64")
    return rows, bad


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("x86")
    p.add_argument("aarch64")
    p.add_argument("--bench", type=Path, help="write the result into this BENCHMARKS.md")
    p.add_argument("--note", action="append", default=[], help="a line for the bench section")
    a = p.parse_args(argv)
    x86, a64 = _load(a.x86), _load(a.aarch64)
    rows, bad = compare(x86, a64)
    for r in rows:
        print(r)
    for b in bad:
        print(f"MISMATCH: {b}", file=sys.stderr)
    if a.bench is not None:
        _write_bench(a.bench, rows, bad, a.note, x86, a64)
    return 1 if bad else 0


def _write_bench(path: Path, rows: list[str], bad: list[str], notes: list[str],
                 x86: dict[str, Any], a64: dict[str, Any]) -> None:  # fmt: skip
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from horizon_nav.batch.bench import _commit, _machine
    from horizon_nav.batch.bench_batch import replace_section

    t = (x86.get("elapsed_s") or {}).get("total"), (a64.get("elapsed_s") or {}).get("total")
    lines = [
        "## aarch64 (the CM4's architecture, under qemu-user)",
        "",
        f"- machine: {_machine()}; commit {_commit()}",
        "- made by `make check-aarch64` (Debian bookworm arm64 Python 3.11 and the lock's "
        "aarch64 wheels, `device/aarch64/`)",
        "",
        f"**{'agree' if not bad else 'DISAGREE'}**: one simulated press (GLD100, 25.5 N 30.5 E) "
        "located on x86-64 and on aarch64:",
        "",
        *[f"- {r}" for r in rows],
        *[f"- mismatch: {b}" for b in bad],
        *[f"- {' '.join(n.split())}" for n in notes],
    ]
    if None not in t:
        lines.append(f"- press compute: x86-64 {t[0]:.2f} s, aarch64 under qemu {t[1]:.2f} s "
                     "(emulated: not the CM4's speed)")  # fmt: skip
    path.write_text(replace_section(path, "aarch64", "\n".join(lines)))


if __name__ == "__main__":
    sys.exit(main())
