"""`horizon-nav locate`'s human-readable output names the fix's integrity."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from horizon_nav.cli import main
from horizon_nav.commands import capture
from horizon_nav.core.integrity.summary import integrity_line


def _integrity(status: str, **kw: Any) -> dict[str, Any]:
    hyp = {"lat_deg": 25.5, "lon_deg": 30.5, "cost": 0.5,
           "covariance_enu_m2": [[4.0, 0.0], [0.0, 4.0]]}  # fmt: skip
    out = {"status": status, "hpl_m": 23.4, "integrity_risk": 1e-5, "test_statistic": 1380.5,
           "threshold": 1523.25, "dof": 1450, "reason": None, "hypotheses": [hyp]}  # fmt: skip
    out.update(kw)
    return out


def test_integrity_line_per_status() -> None:
    assert integrity_line(None) is None
    assert integrity_line(_integrity("ok")) == "integrity: ok, HPL 23.4 m"
    amb = _integrity("ambiguous", hpl_m=812.46, reason="two valleys: press again facing 120",
                     hypotheses=[{}, {}])  # fmt: skip
    assert integrity_line(amb) == (
        "integrity: ambiguous, HPL 812.5 m, 2 hypotheses: two valleys: press again facing 120"
    )
    fault = _integrity("fault", hpl_m=None, test_statistic=4210.5, hypotheses=[],
                       reason="the camera moved between the images: press again")  # fmt: skip
    assert integrity_line(fault) == (
        "integrity: fault, residual test 4210.5 > 1523.2 (1450 dof): the camera moved "
        "between the images: press again"
    )
    assert integrity_line(_integrity("ok", hpl_m=None)) == "integrity: ok, HPL unbounded"
    hidden = _integrity("ok", hidden_fraction=0.314)
    assert integrity_line(hidden) == (
        "integrity: ok, HPL 23.4 m, 31 % of the horizon hidden by near ground"
    )


def _result(ok: bool, integrity: dict[str, Any] | None) -> dict[str, Any]:
    res: dict[str, Any] = {"ok": ok, "reason": None if ok else "solve: the horizon does not fit",
                           "lat_deg": 25.5, "lon_deg": 30.5, "height_m": -1843.0,
                           "elapsed_s": {"total": 3.0}}  # fmt: skip
    if integrity is not None:
        res["integrity"] = integrity
    return res


@pytest.mark.parametrize(
    ("res", "code", "want"),
    [(_result(True, _integrity("ok")), 0, "integrity: ok, HPL 23.4 m"),
     (_result(False, _integrity("fault", test_statistic=2e4, reason="press again")), 1,
      "integrity: fault, HPL 23.4 m, residual test 20000.0 > 1523.2 (1450 dof): press again"),
     (_result(False, _integrity("fault", reason="a star mismatch")), 1,
      "integrity: fault, HPL 23.4 m, residual test 1380.5 <= 1523.2 (1450 dof): a star "
      "mismatch"),
     (_result(True, None), 0, None)],
)  # fmt: skip
def test_locate_prints_the_integrity(res: dict[str, Any], code: int, want: str | None,
                                     monkeypatch: pytest.MonkeyPatch, tmp_path: Path,
                                     capsys: pytest.CaptureFixture[str]) -> None:  # fmt: skip
    monkeypatch.setattr(capture, "locate", lambda **_kw: res)
    assert main(["locate", str(tmp_path), "--dem", str(tmp_path / "x.tif")]) == code
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("fix " if res["ok"] else "no fix: solve")
    if want is None:
        assert not any(line.startswith("integrity") for line in lines)
    else:
        assert lines[-1] == want
