"""Controlled impedance from the named stack-up, the PCB's pair geometry and the skew budgets.

The formula (carrier_board/tools/impedance.py) is checked against a published design example;
the net classes and the DRC rules must be the ones it gives; the routed PCB (read as an
S-expression, tools/lengths.py) must use the class geometry on its differential pairs and keep
every pair within the skew budget of its interface (README "Signal integrity").
"""

from __future__ import annotations

import fnmatch
import json
import sys

import pytest

from .kicad import BOARD

sys.path.insert(0, str(BOARD / "tools"))

import impedance
import lengths


def test_microstrip_formula_against_pozar_example() -> None:
    """Pozar, Microwave Engineering (4th ed.), example 3.7: a 50 ohm microstrip on a
    d = 1.27 mm substrate with er = 2.20 has W/d = 3.081 (W = 3.91 mm), eps_eff = 1.87."""
    d = 1.27
    assert impedance.eps_eff(3.081 * d, d, 2.20) == pytest.approx(1.87, abs=0.005)
    assert impedance.z0_microstrip(3.081 * d, d, 2.20, t=0.0) == pytest.approx(50.0, rel=0.01)
    # and the narrow-strip branch (w/h < 1) meets the wide one at w = h
    lo = impedance.z0_microstrip(0.999 * d, d, 2.2, 0.0)
    hi = impedance.z0_microstrip(1.001 * d, d, 2.2, 0.0)
    assert lo == pytest.approx(hi, rel=0.01)


def test_coupling_factor_limits() -> None:
    """Far apart the pair is two independent lines (2 Z0); closer it couples (lower Zdiff)."""
    z0 = impedance.z0_microstrip(0.16)
    assert impedance.zdiff(0.16, 10.0) == pytest.approx(2 * z0, rel=1e-6)
    assert impedance.zdiff(0.16, 0.1) < impedance.zdiff(0.16, 0.24) < 2 * z0


@pytest.mark.parametrize("name", sorted(impedance.CLASSES))
def test_impedance_class_within_10_percent(name: str) -> None:
    c = impedance.CLASSES[name]
    z = impedance.zdiff(c["width"], c["gap"])
    assert abs(z / c["target"] - 1) <= 0.10, f"{name}: {z:.1f} ohm for a {c['target']} ohm target"
    # the pair keeps the DF40's 0.4 mm pitch (our router's coupled geometry)
    assert c["width"] + c["gap"] == pytest.approx(0.4)


def test_project_net_classes_are_the_impedance_classes() -> None:
    pro = json.loads((BOARD / "carrier_board.kicad_pro").read_text())
    ns = pro["net_settings"]
    classes = {c["name"]: c for c in ns["classes"]}
    patterns = {p["pattern"]: p["netclass"] for p in ns["netclass_patterns"]}
    for name, c in impedance.CLASSES.items():
        assert classes[name]["track_width"] == c["width"]
        assert (classes[name]["diff_pair_width"], classes[name]["diff_pair_gap"]) == (
            c["width"],
            c["gap"],
        )
        for pat in c["patterns"]:
            assert patterns[pat] == name
    # every pair net of the interfaces falls in an impedance class
    for spec in lengths.INTERFACES.values():
        for lane in spec["lanes"] + ([spec["clock"]] if spec["clock"] else []):
            for net in (lane + "_P", lane + "_N"):
                assert any(
                    fnmatch.fnmatchcase(net, p)
                    for c in impedance.CLASSES.values()
                    for p in c["patterns"]
                ), net


def test_dru_has_fab_rules_and_class_geometry() -> None:
    text = (BOARD / "carrier_board.kicad_dru").read_text()
    for needle in (
        "track_width (min 0.09mm)",
        "hole_size (min 0.2mm)",
        "annular_width (min 0.1mm)",
        "hole_clearance (min 0.2mm)",
        "edge_clearance (min 0.3mm)",
    ):
        assert needle in text, needle
    for name, c in impedance.CLASSES.items():
        assert f"A.NetClass == '{name}'" in text and f"(opt {c['width']:.3f}mm)" in text, name


def _pairs():
    for iface, spec in lengths.INTERFACES.items():
        for lane in spec["lanes"] + ([spec["clock"]] if spec["clock"] else []):
            yield iface, lane


@pytest.mark.parametrize(("iface", "lane"), list(_pairs()))
def test_pair_tracks_use_the_class_width(
    iface: str, lane: str, request: pytest.FixtureRequest
) -> None:
    if (iface, lane) in OVER_BUDGET:
        request.applymarker(pytest.mark.xfail(strict=True, reason=OVER_BUDGET[(iface, lane)]))
    segs, _ = lengths.read_copper()
    for net in (lane + "_P", lane + "_N"):
        assert segs.get(net), f"{net} has no tracks"
        cls = next(
            c
            for c in impedance.CLASSES.values()
            if any(fnmatch.fnmatchcase(net, p) for p in c["patterns"])
        )
        widths = {round(s.width, 3) for s in segs[net]}
        assert widths == {cls["width"]}, f"{net}: track widths {widths}, class {cls['width']}"


# Pairs this rev A does not yet bring within budget (README "Status"): strict xfails, so a fix
# shows up as a failure here until it is removed from the list. Every pair is within it now.
OVER_BUDGET: dict[tuple[str, str], str] = {}


def _skew_problems(iface: str) -> list[str]:
    bad = []
    for r in lengths.skew_table():
        if r["interface"] != iface:
            continue
        if r["intra_mm"] > r["intra_budget"]:
            bad.append(f"{r['pair']}: P-N {r['intra_mm']} mm > {r['intra_budget']} mm")
        if r["lane_mm"] is not None and r["lane_mm"] > r["lane_budget"]:
            bad.append(f"{r['pair']}: lane-clock {r['lane_mm']} mm > {r['lane_budget']} mm")
    return bad


@pytest.mark.parametrize("iface", list(lengths.INTERFACES))
def test_skew_within_budget(iface: str, request: pytest.FixtureRequest) -> None:
    """Intra-pair and lane-to-clock skew of every pair of the interface on the routed PCB."""
    if (iface, "skew") in OVER_BUDGET:
        request.applymarker(pytest.mark.xfail(strict=True, reason=OVER_BUDGET[(iface, "skew")]))
    bad = _skew_problems(iface)
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("iface", list(lengths.INTERFACES))
def test_pairs_are_coupled(iface: str, request: pytest.FixtureRequest) -> None:
    """Each pair runs at its class pitch (width + gap) for most of its length: an edge-coupled
    pair, the geometry the impedance table is for (uncoupled, Zdiff drifts to 2 Z0)."""
    if (iface, "coupling") in OVER_BUDGET:
        request.applymarker(pytest.mark.xfail(strict=True, reason=OVER_BUDGET[(iface, "coupling")]))
    segs, _ = lengths.read_copper()
    spec = lengths.INTERFACES[iface]
    loose = []
    for lane in spec["lanes"] + ([spec["clock"]] if spec["clock"] else []):
        net = lane + "_P"
        cls = next(
            c
            for c in impedance.CLASSES.values()
            if any(fnmatch.fnmatchcase(net, p) for p in c["patterns"])
        )
        share = lengths.coupled_fraction(
            segs.get(net, []), segs.get(lane + "_N", []), cls["width"] + cls["gap"]
        )
        if share < 0.8:
            loose.append(f"{lane}: {share:.0%} coupled")
    assert not loose, ", ".join(loose)
