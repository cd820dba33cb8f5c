"""Build carrier_board.kicad_pcb from the schematic's netlist with the pcbnew Python API.

Board: 110 x 80 mm, 4 layers (F.Cu signals, In1.Cu GND plane, In2.Cu +5V plane, B.Cu signals).
Placement: connectors and ICs at fixed positions (PLACE below), every other part next to the
part it shares a signal net with (spiral search for free space). Routing: power pads get a
via to their plane; every other net is routed by router.py (grid maze router, F.Cu/B.Cu).
"""

from __future__ import annotations

import math
from pathlib import Path

import pcbnew

from sexpr import find, find_all, parse, value
import router

FP_DIR = Path("/usr/share/kicad/footprints")
# The two 18650 holders (79 x 22.5 mm each) stand upright in a 54 mm strip on the left; the rest
# of the board (the original 110 x 80 mm layout) sits to their right, shifted by BX.
BX = 54.0
W, H = 110.0 + BX, 80.0
OX, OY = 100.0, 100.0  # board origin on the KiCad page (mm)
PLANES = {"GND": "In1.Cu", "+5V": "In2.Cu"}

# CM4 module outline (55 x 40 mm) on the board, top-left corner; nothing but the two
# receptacles goes under the module (1.5 mm stacking height).
CM4_X, CM4_Y = 2.0 + BX, 2.0
# Connector centres relative to the module corner: TO VERIFY against the CM4 datasheet
# mechanical drawing before fabrication (see README "What remains").
CM4_J1 = (27.6, 12.0)
CM4_J2 = (27.6, 28.0)

# ref: (x, y, rotation degrees) in the 110 x 80 frame right of the cells (x shifted by BX below)
_PLACE = {
    "J1": (2.0 + CM4_J1[0], 2.0 + CM4_J1[1], 0),
    "J2": (2.0 + CM4_J2[0], 2.0 + CM4_J2[1], 0),
    "H1": (3.5, 76.5, 0), "H2": (73.5, 76.5, 0), "H3": (106.5, 3.5, 0), "H4": (62.0, 3.5, 0),
    "H5": (5.5, 5.5, 0), "H6": (53.5, 5.5, 0), "H7": (5.5, 38.5, 0), "H8": (53.5, 38.5, 0),
    # bottom edge
    "J3": (13.0, 75.5, 0), "J11": (26.0, 75.5, 0), "J12": (44.0, 70.8, 0), "J10": (84.5, 64.0, 0),
    # right edge
    "J4": (104.0, 42.0, 90), "J5": (104.0, 20.0, 90), "J6": (104.0, 55.5, 90),
    # top edge
    "J9": (72.0, 4.0, 180), "J7": (84.0, 4.0, 180), "J8": (95.0, 6.0, 0),
    "BZ1": (60.0, 66.0, 0),
    "U3": (78.0, 26.0, 0), "U1": (14.0, 60.0, 0), "Q1": (5.0, 67.0, 0), "U2": (26.0, 60.0, 0),
    "U4": (33.8, 73.0, 0), "U5": (44.0, 58.0, 0), "SW1": (93.0, 14.0, 0), "SW2": (26.0, 67.0, 0),
    "D3": (88.0, 50.0, 0), "D4": (88.0, 53.0, 0), "D5": (88.0, 56.0, 0), "Q2": (74.0, 70.0, 0),
    # battery sheet: charger and boost under the CM4's left half, protection next to the cells;
    # U6 sits 2 mm below the row (y 52, not 50): its top pins (PMID, REGN, BTST, SW) then have a
    # channel under the CSI-2 band's keep-out, and their capacitors room above it
    "U6": (9.0, 52.0, 0), "L1": (16.0, 50.0, 0), "U9": (24.0, 50.0, 0), "L2": (31.0, 51.0, 0),
    "U10": (40.0, 50.0, 0), "U8": (47.0, 50.0, 0), "U7": (4.0, 57.0, 0), "Q3": (3.5, 61.5, 0),
    "SW3": (60.0, 76.5, 0),
    # RTC next to the protection; its CR1220 backup cell on the back, under BT1
    "U11": (3.0, 50.0, 90),
}
PLACE = {ref: (x + BX, y, rot) for ref, (x, y, rot) in _PLACE.items()}
# the cells: upright, + at the bottom; the two NPTH holes between them hold the board there
PLACE.update({"BT1": (12.2, 76.5, 90), "BT2": (40.8, 76.5, 90), "H9": (26.5, 6.0, 0), "H10": (26.5, 74.0, 0),
              "BT3": (12.2, 40.0, 0)})
# Parts on the bottom side, and the mirror axis of the flip.
BACK = {"BT3": "LEFT_RIGHT"}

def _mm(v: float) -> int:
    return pcbnew.FromMM(v)


def _pt(x: float, y: float):
    return pcbnew.VECTOR2I(_mm(OX + x), _mm(OY + y))


def read_netlist(path: Path):
    n = parse(path.read_text())
    comps = []
    for c in find_all(find(n, "components"), "comp"):
        sp = find(c, "sheetpath")
        tstamps = find(c, "tstamps")
        comps.append({
            "ref": value(c, "ref"), "value": value(c, "value"), "footprint": value(c, "footprint"),
            "sheetpath": value(sp, "tstamps"), "sheetname": value(sp, "names"),
            "tstamp": tstamps[1] if tstamps else value(c, "tstamp"),
            "sheetfile": next((p[1] if len(p) > 1 else "" for p in find_all(c, "property")
                               if value(p, "name") == "Sheetfile"), ""),
        })
        for p in find_all(c, "property"):
            if value(p, "name") == "Sheetfile":
                comps[-1]["sheetfile"] = value(p, "value")
    nets = {}
    for net in find_all(find(n, "nets"), "net"):
        nets[value(net, "name")] = [(value(x, "ref"), value(x, "pin")) for x in find_all(net, "node")]
    return comps, nets


def _outline(board):
    pts = [(0, 0), (W, 0), (W, H), (0, H)]
    for a, b in zip(pts, pts[1:] + pts[:1]):
        s = pcbnew.PCB_SHAPE(board)
        s.SetShape(pcbnew.SHAPE_T_SEGMENT)
        s.SetStart(_pt(*a))
        s.SetEnd(_pt(*b))
        s.SetLayer(pcbnew.Edge_Cuts)
        s.SetWidth(_mm(0.1))
        board.Add(s)


def _zone(board, net, layer, rect, priority=0):
    z = pcbnew.ZONE(board)
    z.SetLayer(board.GetLayerID(layer))
    z.SetNet(board.FindNet(net))
    z.SetAssignedPriority(priority)
    z.SetLocalClearance(_mm(0.2))
    z.SetMinThickness(_mm(0.2))
    z.SetPadConnection(pcbnew.ZONE_CONNECTION_THERMAL)
    x0, y0, x1, y1 = rect
    ol = z.Outline()
    ol.NewOutline()
    for x, y in ((x0, y0), (x1, y0), (x1, y1), (x0, y1)):
        ol.Append(_mm(OX + x), _mm(OY + y))
    board.Add(z)
    return z


def _text(board, txt, x, y, size=1.0, layer=pcbnew.F_SilkS):
    t = pcbnew.PCB_TEXT(board)
    t.SetText(txt)
    t.SetPosition(_pt(x, y))
    t.SetLayer(layer)
    t.SetTextSize(pcbnew.VECTOR2I(_mm(size), _mm(size)))
    t.SetTextThickness(_mm(size * 0.15))
    board.Add(t)


def _bbox(fp):
    bb = fp.GetCourtyard(pcbnew.F_CrtYd).BBox() if fp.GetCourtyard(pcbnew.F_CrtYd).OutlineCount() else fp.GetBoundingBox(False)
    return (pcbnew.ToMM(bb.GetLeft()) - OX, pcbnew.ToMM(bb.GetTop()) - OY,
            pcbnew.ToMM(bb.GetRight()) - OX, pcbnew.ToMM(bb.GetBottom()) - OY)


def _overlaps(a, b, gap=0.25):
    return not (a[2] + gap <= b[0] or b[2] + gap <= a[0] or a[3] + gap <= b[1] or b[3] + gap <= a[1])


def build(netlist: Path, out: Path, route: bool = True, pairs_only: bool = False) -> dict:
    """The board from the netlist: placement, planes, then our router (everything, or with
    pairs_only just the DF40 escape, plane vias and coupled pairs, for tools/freeroute.py)."""
    comps, nets = read_netlist(netlist)
    board = pcbnew.BOARD()
    board.SetCopperLayerCount(4)
    ds = board.GetDesignSettings()
    ds.SetCopperLayerCount(4)
    for name in sorted(nets):
        board.Add(pcbnew.NETINFO_ITEM(board, name))
    pin_net = {(r, p): name for name, nodes in nets.items() for r, p in nodes}

    fps = {}
    for c in comps:
        lib, name = c["footprint"].split(":", 1)
        fp = pcbnew.FootprintLoad(str(FP_DIR / f"{lib}.pretty"), name)
        if fp is None:
            raise SystemExit(f"footprint {c['footprint']} not found")
        fp.SetFPID(pcbnew.LIB_ID(lib, name))
        fp.SetReference(c["ref"])
        fp.SetValue(c["value"])
        fp.SetPath(pcbnew.KIID_PATH(f"{c['sheetpath']}{c['tstamp']}"))
        fp.SetSheetname(c["sheetname"])
        fp.SetSheetfile(c.get("sheetfile", ""))
        for pad in fp.Pads():
            net = pin_net.get((c["ref"], pad.GetNumber()))
            if net is not None:
                pad.SetNet(board.FindNet(net))
        board.Add(fp)
        fps[c["ref"]] = fp

    _place(fps, comps, nets)
    _outline(board)
    _text(board, "HORIZON NAV CARRIER rev A", 70.0 + BX, 45.0, 1.2)
    _text(board, "generated: tools/generate.py", 70.0 + BX, 47.5, 0.8)
    # planes: In1 GND, In2 +5V (whole board)
    _zone(board, "GND", "In1.Cu", (0.3, 0.3, W - 0.3, H - 0.3))
    _zone(board, "+5V", "In2.Cu", (0.3, 0.3, W - 0.3, H - 0.3))

    stats = {"routed": [], "unrouted": []}
    if route:
        stats = router.route_board(board, (OX, OY, W, H), PLANES, pairs_only=pairs_only)
    pcbnew.SaveBoard(str(out), board, True)
    # zone filling needs a fully initialised board: reload it from the file, fill, save
    board = pcbnew.LoadBoard(str(out))
    board.BuildConnectivity()
    pcbnew.ZONE_FILLER(board).Fill(board.Zones())
    pcbnew.SaveBoard(str(out), board, True)
    _prune_dangling_with_drc(out)
    return stats


def _place(fps, comps, nets) -> None:
    """Fixed positions (PLACE, BACK), then every other part next to a placed part it shares a
    signal net with (spiral search for free space), or near its sheet's anchor."""
    placed: dict[str, tuple] = {}
    keepouts = [(CM4_X, CM4_Y, CM4_X + 55.0, CM4_Y + 40.0),  # under the module
                (0.0, 0.0, BX - 1.0, H),  # the cells' strip
                (BX + 86.0, 17.0, BX + 101.5, 50.5),  # in front of the FPCs: the pairs' approach
                (BX + 0.0, 42.0, BX + 101.5, 46.5),  # the CSI-2 bundle's way under the module
                (BX + 40.0, 6.0, BX + 60.0, 30.0)]  # the DSI bundle's way past the module's right end
    for ref, (x, y, rot) in PLACE.items():
        fp = fps[ref]
        fp.SetOrientationDegrees(rot)
        fp.SetPosition(_pt(x, y))
        if ref in BACK:
            fp.Flip(fp.GetPosition(), getattr(pcbnew, f"FLIP_DIRECTION_{BACK[ref]}"))
        placed[ref] = _bbox(fp)
    signal_of = {}
    for name, nodes in nets.items():
        if name in PLANES or name in ("+3V3",) or name.startswith("unconnected"):
            continue
        for r, _ in nodes:
            signal_of.setdefault(r, []).append(name)
    order = [c["ref"] for c in comps if c["ref"] not in placed]
    # parts sharing a net with a placed part go next to it; the rest near their sheet's anchor
    sheet_anchor = {"/cm4/": "J1", "/power/": "U1", "/camera/": "J4", "/display/": "J5", "/imu/": "U3",
                    "/battery/": "U6", "/rtc/": "U11",
                    "/userio/": "Q2", "/ethernet/": "J10", "/usb_sd/": "J12"}
    comp_by_ref = {c["ref"]: c for c in comps}
    for _ in range(3):
        for ref in list(order):
            anchor = None
            for net in signal_of.get(ref, []):
                for r, p in nets[net]:
                    if r in placed and r != ref:
                        anchor = (r, p)
                        break
                if anchor:
                    break
            if anchor is None and _ < 2:
                continue
            fp = fps[ref]
            if anchor is None:
                a = fps[sheet_anchor.get(comp_by_ref[ref]["sheetname"], "J1")]
                ax, ay = pcbnew.ToMM(a.GetPosition().x) - OX, pcbnew.ToMM(a.GetPosition().y) - OY
            else:
                pad = next(pd for pd in fps[anchor[0]].Pads() if pd.GetNumber() == anchor[1])
                ax, ay = pcbnew.ToMM(pad.GetPosition().x) - OX, pcbnew.ToMM(pad.GetPosition().y) - OY
            _place_near(fp, ax, ay, placed, keepouts)
            placed[ref] = _bbox(fp)
            order.remove(ref)


def _prune_dangling_with_drc(out: Path) -> None:
    """Delete the track stubs KiCad's DRC calls dangling (left by incomplete connections)."""
    import json
    import subprocess
    import tempfile

    for _ in range(5):
        with tempfile.TemporaryDirectory() as tmp:
            rep = Path(tmp) / "drc.json"
            subprocess.run(["kicad-cli", "pcb", "drc", "--severity-all", "--format", "json", "-o", str(rep), str(out)],
                           check=False, capture_output=True)
            data = json.loads(rep.read_text())
        ids = {i["uuid"] for v in data["violations"] if v["type"] in ("track_dangling", "via_dangling")
               for i in v["items"]}
        if not ids:
            return
        # a fresh process per pass: pcbnew does not like loading a board twice in one process
        script = (
            "import sys, pcbnew\n"
            "b = pcbnew.LoadBoard(sys.argv[1]); ids = set(sys.argv[2:])\n"
            "[b.Remove(t) for t in list(b.GetTracks()) if t.m_Uuid.AsString() in ids]\n"
            "b.BuildConnectivity(); pcbnew.ZONE_FILLER(b).Fill(b.Zones())\n"
            "pcbnew.SaveBoard(sys.argv[1], b, True)\n"
        )
        subprocess.run(["/usr/bin/python3", "-c", script, str(out), *sorted(ids)], check=True, capture_output=True)


def _place_near(fp, ax, ay, placed, keepouts):
    """Spiral out from (ax, ay) until the footprint's courtyard is free and on the board."""
    for rot in (0, 90):
        fp.SetOrientationDegrees(rot)
        for k in range(0, 6000):
            r = 0.5 * math.sqrt(k) * 1.6
            t = k * 2.39996
            x, y = round(ax + r * math.cos(t), 1), round(ay + r * math.sin(t), 1)
            fp.SetPosition(_pt(x, y))
            bb = _bbox(fp)
            if bb[0] < 1.0 or bb[1] < 1.0 or bb[2] > W - 1.0 or bb[3] > H - 1.0:
                continue
            if any(_overlaps(bb, o) for o in placed.values()) or any(_overlaps(bb, o, 0.0) for o in keepouts):
                continue
            return
    raise SystemExit(f"no room for {fp.GetReference()}")
