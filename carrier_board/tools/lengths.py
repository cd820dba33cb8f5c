"""Track lengths, widths and pair coupling read from the .kicad_pcb file (no pcbnew needed).

    python3 carrier_board/tools/lengths.py   # the skew table of the README

Used by tests/carrier_board/test_signal_integrity.py and the README's skew table. A net's
routed length is the sum of its track segments plus, per via, the board thickness between
the layers it joins (a pair that changes layer does so with a via in each track, so P and N
get the same count).
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from sexpr import find, find_all, parse  # noqa: E402

PCB = HERE.parent / "carrier_board.kicad_pcb"
BOARD_THICKNESS = 1.6
# Skew budgets per interface (mm of track, F.Cu microstrip at ~5.8 ps/mm; see the README):
# intra-pair P-N, and each data lane against the clock lane (MIPI D-PHY only).
INTERFACES = {
    "CSI-2 CAM1": {"lanes": ["CAM1_D0", "CAM1_D1", "CAM1_D2", "CAM1_D3"], "clock": "CAM1_C",
                   "intra_mm": 0.15, "lane_mm": 1.0},
    "DSI1": {"lanes": ["DSI1_D0", "DSI1_D1"], "clock": "DSI1_C", "intra_mm": 0.15, "lane_mm": 1.0},
    "Ethernet": {"lanes": ["ETH_TRD0", "ETH_TRD1", "ETH_TRD2", "ETH_TRD3"], "clock": None,
                 "intra_mm": 1.25, "lane_mm": None},
    "USB 2.0": {"lanes": ["USB2"], "clock": None, "intra_mm": 1.25, "lane_mm": None},
}


@dataclass(frozen=True)
class Seg:
    x0: float
    y0: float
    x1: float
    y1: float
    width: float
    layer: str

    @property
    def length(self) -> float:
        return math.hypot(self.x1 - self.x0, self.y1 - self.y0)


def _net_names(tree: list) -> dict[str, str]:
    """Net code -> name (KiCad 9 writes `(net N "name")` at the top)."""
    return {str(n[1]): str(n[2]) for n in find_all(tree, "net") if len(n) > 2}


def _net_of(item: list, names: dict[str, str]) -> str:
    n = find(item, "net")
    if n is None:
        return ""
    return names.get(str(n[1]), str(n[1])) if len(n) == 2 else str(n[2])


def read_copper(path: Path = PCB) -> tuple[dict[str, list[Seg]], dict[str, int]]:
    """Track segments and via counts per net name."""
    tree = parse(path.read_text())
    names = _net_names(tree)
    segs: dict[str, list[Seg]] = {}
    vias: dict[str, int] = {}
    for s in find_all(tree, "segment"):
        st, en = find(s, "start"), find(s, "end")
        seg = Seg(float(st[1]), float(st[2]), float(en[1]), float(en[2]), float(find(s, "width")[1]),
                  str(find(s, "layer")[1]))
        segs.setdefault(_net_of(s, names), []).append(seg)
    for v in find_all(tree, "via"):
        net = _net_of(v, names)
        vias[net] = vias.get(net, 0) + 1
    return segs, vias


def net_length(segs: dict[str, list[Seg]], vias: dict[str, int], net: str) -> float:
    return sum(s.length for s in segs.get(net, [])) + vias.get(net, 0) * BOARD_THICKNESS


def _point_seg_dist(px: float, py: float, s: Seg) -> float:
    dx, dy = s.x1 - s.x0, s.y1 - s.y0
    L2 = dx * dx + dy * dy
    t = 0.0 if L2 == 0 else max(0.0, min(1.0, ((px - s.x0) * dx + (py - s.y0) * dy) / L2))
    return math.hypot(px - (s.x0 + t * dx), py - (s.y0 + t * dy))


def coupled_fraction(a: list[Seg], b: list[Seg], pitch: float, tol: float = 0.03) -> float:
    """Share of a's track length that runs at `pitch` (centre to centre) from b: sampled every
    0.05 mm along a, a sample counts when its distance to the nearest b segment is pitch +- tol."""
    total = coupled = 0.0
    for s in a:
        n = max(1, int(s.length / 0.05))
        for k in range(n):
            t = (k + 0.5) / n
            px, py = s.x0 + t * (s.x1 - s.x0), s.y0 + t * (s.y1 - s.y0)
            d = min((_point_seg_dist(px, py, o) for o in b if o.layer == s.layer), default=math.inf)
            total += s.length / n
            if abs(d - pitch) <= tol:
                coupled += s.length / n
    return coupled / total if total else 0.0


def skew_table(path: Path = PCB) -> list[dict]:
    """Per pair: lengths of P and N, intra-pair skew, skew of the lane against its clock."""
    segs, vias = read_copper(path)
    rows = []
    for iface, spec in INTERFACES.items():
        clock = None
        if spec["clock"]:
            c = spec["clock"]
            clock = (net_length(segs, vias, c + "_P") + net_length(segs, vias, c + "_N")) / 2
        for lane in spec["lanes"] + ([spec["clock"]] if spec["clock"] else []):
            p, n = net_length(segs, vias, lane + "_P"), net_length(segs, vias, lane + "_N")
            rows.append({
                "interface": iface, "pair": lane, "p_mm": round(p, 3), "n_mm": round(n, 3),
                "intra_mm": round(abs(p - n), 3), "intra_budget": spec["intra_mm"],
                "lane_mm": None if clock is None or lane == spec["clock"] else round(abs((p + n) / 2 - clock), 3),
                "lane_budget": spec["lane_mm"],
            })
    return rows


if __name__ == "__main__":
    print("| interface | pair | P mm | N mm | P-N mm (budget) | lane - clock mm (budget) |")
    print("| --- | --- | --- | --- | --- | --- |")
    for r in skew_table():
        lane = "-" if r["lane_mm"] is None else f"{r['lane_mm']:.3f} ({r['lane_budget']})"
        print(f"| {r['interface']} | {r['pair']} | {r['p_mm']:.2f} | {r['n_mm']:.2f} | "
              f"{r['intra_mm']:.3f} ({r['intra_budget']}) | {lane} |")
