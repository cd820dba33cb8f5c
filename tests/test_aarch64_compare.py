"""`device/aarch64/compare.py`: the x86 and aarch64 fixes of one press agree or are refused."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _compare() -> ModuleType:
    spec = importlib.util.spec_from_file_location("a64_compare", ROOT / "device/aarch64/compare.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _fix(east_m: float = 0.0, up_m: float = 0.0, hpl: float = 4.0) -> dict[str, Any]:
    r = 1_737_400.0
    return {"ok": True, "reason": None, "position_body_m": [r + up_m, east_m, 0.0],
            "covariance_enu_m2": [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.25]],
            "integrity": {"status": "ok", "hpl_m": hpl},
            "elapsed_s": {"total": 0.5}}  # fmt: skip


def test_fixes_a_millimetre_apart_agree() -> None:
    rows, bad = _compare().compare(_fix(), _fix(east_m=0.001))
    assert not bad and any("horizontal difference 1.00 mm" in r for r in rows)


@pytest.mark.parametrize(
    ("other", "what"),
    [(_fix(east_m=0.2), "apart"), (_fix(up_m=0.1), "heights"), (_fix(hpl=5.0), "HPL"),
     ({**_fix(), "ok": False, "reason": "stars: none"}, "ok:")],
)  # fmt: skip
def test_a_difference_beyond_the_tolerance_is_named(other: dict[str, Any], what: str) -> None:
    _rows, bad = _compare().compare(_fix(), other)
    assert bad and what in bad[0]


def test_the_command_writes_its_section(tmp_path: Path) -> None:
    x, a = tmp_path / "x.json", tmp_path / "a.json"
    x.write_text(json.dumps(_fix()))
    a.write_text(json.dumps(_fix(east_m=0.3)))
    bench = tmp_path / "B.md"
    bench.write_text("# Benchmarks\n")
    assert (
        _compare().main([str(x), str(a), "--bench", str(bench), "--note", "tests: 9 passed"]) == 1
    )
    text = bench.read_text()
    assert "<!-- section: aarch64 -->" in text and "DISAGREE" in text and "9 passed" in text
