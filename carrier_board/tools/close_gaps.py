#!/usr/bin/env python3
"""Close the connections Freerouting left open with our maze router, on the finished board.

    /usr/bin/python3 carrier_board/tools/close_gaps.py [board.kicad_pcb]

Runs `kicad-cli pcb drc` for the unconnected items, then for each (shortest first) an A* on
router.py's F.Cu/B.Cu grid at 0.1 mm (``GRID``: Freerouting leaves no free cell at 0.2) from one side's copper (the DRC item's whole connected
cluster: pads, tracks, vias) to the other's. Everything already on the board is an obstacle:
pads as in router.py, every foreign track and via grown by its half width, the clearance and
half our track (plus slack for the grid's straight steps); a new via also keeps clear of the
tracks Freerouting put on the inner layers. A path that starts or ends on a track or via gets a
short stub from its grid cell to the exact point on that copper (splitting the track there, so
track ends meet track ends). Then rip-up and retry, gap by gap: a path that may cross other
nets' ordinary copper (not pads, planes' nets or the impedance classes' pairs) at a cost, that
copper removed, the gap routed first, the ripped nets routed again, the leftover ends pruned;
kept only if DRC then has fewer unconnected items and no violation (each trial in fresh
processes on a copy: pcbnew does not like loading a board twice). Deterministic for a given
board; what it cannot reach stays open and DRC still reports it. Used by generate.py after
Freerouting (about 11 minutes on this board, most of it the rip-up trials).
"""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pcbnew

sys.path.insert(0, str(Path(__file__).resolve().parent))
import pcb as pcb_mod  # noqa: E402
import router  # noqa: E402
from router import TRACK  # noqa: E402

CLEAR = 0.1  # the fab rules: pad to track 0.1 mm, other copper 0.09 mm
SLACK = 0.03
FRAME = (100.0, 100.0, 164.0, 80.0)  # pcb.OX, OY, W, H (pcb.py needs no import here)
BUDGET = int(os.environ.get("CLOSE_GAPS_BUDGET", 8 * router.MAX_EXPAND))
# half router.py's pitch: Freerouting packs tracks closer than that grid allows (around the
# QFN charger almost every 0.2 mm cell is taken); the spacing below is exact, not by cells
GRID = 0.1


def _mm(v):
    return pcbnew.ToMM(v)


def _seg_dist(px, py, ax, ay, bx, by):
    dx, dy = bx - ax, by - ay
    L2 = dx * dx + dy * dy
    t = 0.0 if L2 == 0 else max(0.0, min(1.0, ((px - ax) * dx + (py - ay) * dy) / L2))
    qx, qy = ax + t * dx, ay + t * dy
    return math.hypot(px - qx, py - qy), (qx, qy)


class GapGrid(router.Grid):
    """router.Grid (at GRID pitch) plus the board's existing copper as obstacles."""

    def __init__(self, board, frame):
        router.G = GRID
        super().__init__(board, frame)
        self.viablock = bytearray(self.N)
        self.cores = {(L, i) for _p, net, layers, core in self.pads for L in layers for i in core}
        # base: what no rip-up may move (pads, the board edge, the fixed nets' copper)
        self.base = [list(po) for po in self.pad_owner]
        for t in board.GetTracks():
            self.add(t)
        self.claim_cores()
        for _pad, net, layers, core in self.pads:
            if net >= 0:
                for L in layers:
                    for i in core:
                        self.base[L][i] = net

    def add(self, t):
        """An item of copper as an obstacle to the other nets (exact distances)."""
        self._targets = [self.pad_owner] if rippable(t) else [self.pad_owner, self.base]
        if True:
            net = t.GetNetCode()
            if t.Type() == pcbnew.PCB_VIA_T:
                x, y = _mm(t.GetPosition().x), _mm(t.GetPosition().y)
                r = _mm(t.GetWidth(pcbnew.F_Cu)) / 2
                self._mark_seg(net, (0, 1), x, y, x, y, r + CLEAR + TRACK / 2 + SLACK)
                return
            lay = t.GetLayer()
            a, b = t.GetStart(), t.GetEnd()
            ax, ay, bx, by = _mm(a.x), _mm(a.y), _mm(b.x), _mm(b.y)
            w = _mm(t.GetWidth())
            if lay in (pcbnew.F_Cu, pcbnew.B_Cu):
                L = 0 if lay == pcbnew.F_Cu else 1
                self._mark_seg(net, (L,), ax, ay, bx, by, w / 2 + CLEAR + TRACK / 2 + SLACK)
            else:  # an inner-layer track: no via of another net through it
                self._mark_seg(net, (), ax, ay, bx, by, w / 2 + CLEAR + router.VIA_D / 2 + SLACK, via=True)

    def _mark_seg(self, net, layers, ax, ay, bx, by, grow, via=False):
        cx0, cy0 = self.cell(min(ax, bx) - grow, min(ay, by) - grow)
        cx1, cy1 = self.cell(max(ax, bx) + grow, max(ay, by) + grow)
        for y in range(max(cy0 - 1, 0), min(cy1 + 2, self.ny)):
            for x in range(max(cx0 - 1, 0), min(cx1 + 2, self.nx)):
                px, py = self.ox + x * GRID, self.oy + y * GRID
                if _seg_dist(px, py, ax, ay, bx, by)[0] > grow:
                    continue
                i = y * self.nx + x
                if via:
                    self.viablock[i] = 1
                for L in layers:
                    for arr in getattr(self, "_targets", [self.pad_owner]):
                        po = arr[L]
                        if po[i] == -1:
                            po[i] = net
                        elif po[i] != net:
                            po[i] = -2

    def via_ok(self, i, net):
        """A 0.4 mm via: no foreign copper within its radius less half a track (the cells'
        marks carry the rest of the clearance), not in a pad, not through an inner track."""
        nx = self.nx
        x, y = i % nx, i // nx
        if self.viablock[i] or x < 6 or y < 6 or x >= nx - 6 or y >= self.ny - 6:
            return False
        for L in (0, 1):
            po, t = self.pad_owner[L], self.trk[L]
            for dy in range(-2, 3):
                for dx in range(-2, 3):
                    if dx * dx + dy * dy > 5:
                        continue
                    j = i + dy * nx + dx
                    if po[j] not in (-1, net) or (L, j) in self.cores:
                        return False
                    if t[j] != -1 and t[j] != net:
                        return False
        return True


FIXED_CLASSES = ("MIPI_100R", "ETH_100R", "USB_90R")  # the coupled pairs: never ripped up
PLANE_NETS = ("GND", "+5V")


def rippable(t) -> bool:
    """A track or via a rip-up may remove: not a plane net's, not an impedance class's."""
    name = t.GetNetname()
    return (name not in PLANE_NETS and t.GetNetClassName() not in FIXED_CLASSES
            and not name.endswith(("_P", "_N")))  # pairs even without the .kicad_pro's classes


RIP_COST = 8  # per cell of another net's (rippable) copper a rip-up path crosses


def _astar_rip(grid, net, sources, targets, max_expand=BUDGET):
    """router._astar, but another net's rippable copper is passable at RIP_COST a cell."""
    nx, N = grid.nx, grid.N
    base, po = grid.base, grid.pad_owner

    def cost(L, j):
        if base[L][j] not in (-1, net):
            return None
        return 1 if po[L][j] in (-1, net) else 1 + RIP_COST

    def via_cost(i):
        x, y = i % nx, i // nx
        if grid.viablock[i] or x < 6 or y < 6 or x >= nx - 6 or y >= grid.ny - 6:
            return None
        extra = 0
        for L in (0, 1):
            for dy in range(-2, 3):
                for dx in range(-2, 3):
                    if dx * dx + dy * dy > 5:
                        continue
                    j = i + dy * nx + dx
                    if base[L][j] not in (-1, net) or (L, j) in grid.cores:
                        return None
                    if po[L][j] not in (-1, net):
                        extra = 3 * RIP_COST
        return router.VIA_COST + extra

    def step(L, j, is_target):
        return 1 if is_target else cost(L, j)

    def via(L, i):
        c, c2 = via_cost(i), cost(1 - L, i)
        return None if c is None or c2 is None else c + c2 - 1

    return router.grid_astar(nx, N, sources, targets, step, via, max_expand)


def _in_the_way(board, grid, path, net):
    """The rippable tracks and vias of other nets within clearance of a path's cells."""
    cells = {}
    vias = [path[k][1] for k in range(1, len(path)) if path[k][0] != path[k - 1][0]]
    for L, i in path:
        cells.setdefault(L, []).append(grid.center(i))
    out = []
    for t in board.GetTracks():
        if t.GetNetCode() == net or not rippable(t):
            continue
        if t.Type() == pcbnew.PCB_VIA_T:
            x, y = _mm(t.GetPosition().x), _mm(t.GetPosition().y)
            ax, ay, bx, by, layers = x, y, x, y, (0, 1)
            reach = _mm(t.GetWidth(pcbnew.F_Cu)) / 2 + CLEAR + TRACK / 2 + SLACK
        else:
            a, b = t.GetStart(), t.GetEnd()
            ax, ay, bx, by = _mm(a.x), _mm(a.y), _mm(b.x), _mm(b.y)
            lay = t.GetLayer()
            layers = (0,) if lay == pcbnew.F_Cu else (1,) if lay == pcbnew.B_Cu else ()
            reach = _mm(t.GetWidth()) / 2 + CLEAR + TRACK / 2 + SLACK
            if not layers:  # inner layer: only our vias can hit it
                reach = _mm(t.GetWidth()) / 2 + CLEAR + router.VIA_D / 2 + SLACK
                if any(_seg_dist(*grid.center(i), ax, ay, bx, by)[0] <= reach for i in vias):
                    out.append(t)
                continue
        via_reach = reach - TRACK / 2 + router.VIA_D / 2
        if any(_seg_dist(px, py, ax, ay, bx, by)[0] <= reach for L in layers for px, py in cells.get(L, [])) or \
                any(_seg_dist(*grid.center(i), ax, ay, bx, by)[0] <= via_reach for i in vias):
            out.append(t)
    return out


def rip_for(pcb: Path, a: str, b: str, out: Path) -> int:
    """One rip-up attempt for the gap (a, b): a path through other nets' rippable copper,
    that copper removed, the gap routed on the freed board (saved to `out`); the ripped nets'
    own gaps are left for close(). Returns the number of items ripped (0: no attempt)."""
    board = pcbnew.LoadBoard(str(pcb))
    by_uuid = {t.m_Uuid.AsString(): t for t in board.GetTracks()}
    by_uuid.update({p.m_Uuid.AsString(): p for fp in board.GetFootprints() for p in fp.Pads()})
    ia, ib = by_uuid[a], by_uuid[b]
    code = ia.GetNetCode()
    grid = GapGrid(board, FRAME)
    groups = _clusters(board, code)
    ga = next(g for g in groups if any(x.m_Uuid.AsString() == a for x in g))
    gb = next(g for g in groups if any(x.m_Uuid.AsString() == b for x in g))
    src, dst = _anchors(grid, ga), _anchors(grid, gb)
    src = {c: v for c, v in src.items() if v is None or grid.base[c[0]][c[1]] in (-1, code)}
    dst = {c: v for c, v in dst.items() if v is None or grid.base[c[0]][c[1]] in (-1, code)}
    if not src or not dst:
        return 0
    path = _astar_rip(grid, code, list(src), list(dst))
    if path is None:
        return 0
    victims = _in_the_way(board, grid, path, code)
    names = sorted({t.GetNetname() for t in victims})
    for t in victims:
        board.Remove(t)
    print(f"close_gaps: rip-up for {ia.GetNetname()}: {len(victims)} items of {' '.join(names)}")
    if not victims:
        return 0
    # the gap first, on the freed board (a fresh grid: marks cannot be taken back)
    ok = _close_jobs(board, GapGrid(board, FRAME), [(0.0, "", a, b)]) == 1
    if not ok:
        return 0
    board.BuildConnectivity()
    pcbnew.SaveBoard(str(out), board, True)
    return len(victims)


def _clusters(board, code):
    """The connected groups of one net's copper (pads, tracks, vias) by contact."""
    pads = [p for fp in board.GetFootprints() for p in fp.Pads() if p.GetNetCode() == code]
    trks = [t for t in board.GetTracks() if t.GetNetCode() == code]
    items = pads + trks
    parent = list(range(len(items)))

    def find(k):
        while parent[k] != k:
            parent[k] = parent[parent[k]]
            k = parent[k]
        return k

    def join(a, b):
        parent[find(a)] = find(b)

    n = len(pads)
    for k, t in enumerate(trks, n):
        if t.Type() == pcbnew.PCB_VIA_T:
            ends = [t.GetPosition()]
        else:
            ends = [t.GetStart(), t.GetEnd()]
        for e in ends:
            for j, it in enumerate(items):
                if j == k:
                    continue
                if j < n:
                    if it.IsOnLayer(t.GetLayer()) or t.Type() == pcbnew.PCB_VIA_T and it.HasHole():
                        if it.HitTest(e, 0):
                            join(j, k)
                    elif t.Type() == pcbnew.PCB_VIA_T and any(it.IsOnLayer(L) for L in (pcbnew.F_Cu, pcbnew.B_Cu)):
                        if it.HitTest(e, 0):
                            join(j, k)
                elif it.Type() == pcbnew.PCB_VIA_T or t.Type() == pcbnew.PCB_VIA_T or it.GetLayer() == t.GetLayer():
                    if it.HitTest(e, 0):
                        join(j, k)
    groups = {}
    for k, it in enumerate(items):
        groups.setdefault(find(k), []).append(it)
    return list(groups.values())


def _anchors(grid, items):
    """Grid cells (L, i) of a copper group -> the exact point and item to attach a stub to
    (None: the cell is inside a pad, no stub)."""
    out = {}
    for it in items:
        if it.Type() == pcbnew.PCB_PAD_T:
            for pad, _net, layers, core in grid.pads:
                if pad.m_Uuid.AsString() == it.m_Uuid.AsString():
                    for L in layers:
                        for i in core:
                            out[(L, i)] = None
        elif it.Type() == pcbnew.PCB_VIA_T:
            x, y = _mm(it.GetPosition().x), _mm(it.GetPosition().y)
            cx, cy = grid.cell(x, y)
            for L in (0, 1):
                out.setdefault((L, cy * grid.nx + cx), ((x, y), it))
        elif it.GetLayer() in (pcbnew.F_Cu, pcbnew.B_Cu):
            L = 0 if it.GetLayer() == pcbnew.F_Cu else 1
            a, b = it.GetStart(), it.GetEnd()
            ax, ay, bx, by = _mm(a.x), _mm(a.y), _mm(b.x), _mm(b.y)
            cx0, cy0 = grid.cell(min(ax, bx), min(ay, by))
            cx1, cy1 = grid.cell(max(ax, bx), max(ay, by))
            for y in range(cy0 - 1, cy1 + 2):
                for x in range(cx0 - 1, cx1 + 2):
                    px, py = grid.ox + x * GRID, grid.oy + y * GRID
                    d, q = _seg_dist(px, py, ax, ay, bx, by)
                    if d <= 0.08:
                        out.setdefault((L, y * grid.nx + x), (q, it))
    return out


def _stub(board, grid, netinfo, cell, anchor, width):
    """A track from the path's end cell to the exact point on the copper it starts from."""
    if anchor is None:
        return
    (qx, qy), it = anchor
    L, i = cell
    cx, cy = grid.center(i)
    layer = (pcbnew.F_Cu, pcbnew.B_Cu)[L]
    q = pcbnew.VECTOR2I(pcbnew.FromMM(qx), pcbnew.FromMM(qy))
    if it.Type() == pcbnew.PCB_VIA_T:
        q = it.GetPosition()
    near = [e for e in ((it.GetStart(), it.GetEnd()) if it.Type() == pcbnew.PCB_TRACE_T else ())
            if abs(e.x - q.x) + abs(e.y - q.y) <= 2000]  # within 2 um of an end: that end
    if near:
        q = pcbnew.VECTOR2I(near[0].x, near[0].y)
        qx, qy = _mm(q.x), _mm(q.y)
    elif it.Type() == pcbnew.PCB_TRACE_T:
        end = pcbnew.VECTOR2I(it.GetEnd().x, it.GetEnd().y)  # (a copy: GetEnd is a reference) split the track at q: track ends meet track ends
        it.SetEnd(q)
        rest = router._track(board, it.GetNet(), (qx, qy), (_mm(end.x), _mm(end.y)), it.GetLayer(), _mm(it.GetWidth()))
        rest.SetStart(q)
        rest.SetEnd(end)
    if math.hypot(cx - qx, cy - qy) > 1e-4:
        t = router._track(board, netinfo, (cx, cy), (qx, qy), layer, width)
        t.SetEnd(q)


def _unconnected(pcb: Path):
    with tempfile.TemporaryDirectory() as tmp:
        rep = Path(tmp) / "drc.json"
        subprocess.run(["kicad-cli", "pcb", "drc", "--severity-all", "--format", "json", "-o", str(rep), str(pcb)],
                       check=False, capture_output=True)
        data = json.loads(rep.read_text())
    return [[i["uuid"] for i in u["items"]] for u in data["unconnected_items"]]


def close(pcb: Path) -> tuple[int, int]:
    """Route what DRC reports unconnected; returns (open before, connections closed)."""
    gaps = _unconnected(pcb)
    if not gaps:
        return 0, 0
    board = pcbnew.LoadBoard(str(pcb))
    by_uuid = {t.m_Uuid.AsString(): t for t in board.GetTracks()}
    by_uuid.update({p.m_Uuid.AsString(): p for fp in board.GetFootprints() for p in fp.Pads()})
    grid = GapGrid(board, FRAME)
    jobs = []
    for a, b in gaps:
        ia, ib = by_uuid.get(a), by_uuid.get(b)
        if ia is None or ib is None:
            continue
        pa, pb = ia.GetPosition(), ib.GetPosition()
        jobs.append((abs(_mm(pa.x - pb.x)) + abs(_mm(pa.y - pb.y)), ia.GetNetname(), a, b))
    jobs.sort()
    closed = _close_jobs(board, grid, jobs)
    board.BuildConnectivity()
    pcbnew.ZONE_FILLER(board).Fill(board.Zones())
    pcbnew.SaveBoard(str(pcb), board, True)
    return len(gaps), closed


def _close_jobs(board, grid, jobs) -> int:
    by_uuid = {t.m_Uuid.AsString(): t for t in board.GetTracks()}
    by_uuid.update({p.m_Uuid.AsString(): p for fp in board.GetFootprints() for p in fp.Pads()})
    closed = 0
    for _d, name, a, b in jobs:
        ia, ib = by_uuid[a], by_uuid[b]
        code = ia.GetNetCode()
        name = ia.GetNetname()
        groups = _clusters(board, code)
        ga = next(g for g in groups if any(x.m_Uuid.AsString() == a for x in g))
        gb = next(g for g in groups if any(x.m_Uuid.AsString() == b for x in g))
        if ga is gb:
            continue  # joined by an earlier gap of the same net
        src, dst = _anchors(grid, ga), _anchors(grid, gb)
        # a stub's cell must be clear of other nets (pad cores are the pad's own copper)
        src = {c: v for c, v in src.items() if v is None or grid.free(c[0], c[1], code)}
        dst = {c: v for c, v in dst.items() if v is None or grid.free(c[0], c[1], code)}
        if not src or not dst:
            print(f"close_gaps: {name}: no F.Cu/B.Cu copper to start from")
            continue
        path = router._astar(grid, code, list(src), list(dst), False, BUDGET)
        if path is None:
            print(f"close_gaps: {name}: no path")
            continue
        netinfo = board.FindNet(name)
        width = router.pair_width(name)
        before = {t.m_Uuid.AsString() for t in board.GetTracks()}
        router._emit(board, grid, netinfo, path, False, width)
        _stub(board, grid, netinfo, path[0], src[path[0]], width)
        _stub(board, grid, netinfo, path[-1], dst[path[-1]], width)
        for t in board.GetTracks():
            if t.m_Uuid.AsString() not in before:
                grid.add(t)
        closed += 1
        if os.environ.get("CLOSE_GAPS_DEBUG"):
            print("  from", path[0], grid.center(path[0][1]), src[path[0]] and src[path[0]][0],
                  "to", path[-1], grid.center(path[-1][1]), dst[path[-1]] and dst[path[-1]][0])
        print(f"close_gaps: {name}: {len(path)} cells, {sum(1 for p, q in zip(path, path[1:]) if p[0] != q[0])} vias")
    return closed


def _drc_counts(pcb: Path) -> tuple[int, int]:
    with tempfile.TemporaryDirectory() as tmp:
        rep = Path(tmp) / "drc.json"
        subprocess.run(["kicad-cli", "pcb", "drc", "--severity-all", "--format", "json", "-o", str(rep), str(pcb)],
                       check=False, capture_output=True)
        data = json.loads(rep.read_text())
    if data["violations"]:
        print("close_gaps: violations:", "; ".join(f"{v['type']} {[(i['description'], i['pos']) for i in v['items']]}"
                                                     for v in data["violations"]))
    return len(data["violations"]), len(data["unconnected_items"])


def _self(*args) -> None:
    """This script in a fresh process (pcbnew does not like loading a board twice)."""
    subprocess.run(["/usr/bin/python3", str(Path(__file__).resolve()), *map(str, args)], check=True)


def main() -> int:
    args = sys.argv[1:]
    if args and args[0] == "--rip":  # internal: one rip-up attempt
        _, pcb, a, b, out = args
        rip_for(Path(pcb), a, b, Path(out))
        return 0
    if args and args[0] == "--plain":
        before, closed = close(Path(args[1]))
        print(f"close_gaps: {before} unconnected, {closed} routed")
        return 0
    if args and args[0] in ("-h", "--help"):
        print(__doc__)
        return 0
    pcb = Path(args[0]) if args else Path(__file__).resolve().parents[1] / "carrier_board.kicad_pcb"
    if not pcb.is_file() or pcb.suffix != ".kicad_pcb":
        print(f"close_gaps: {pcb} is not a .kicad_pcb file; give the routed board "
              "(default: carrier_board/carrier_board.kicad_pcb)", file=sys.stderr)
        return 2
    _self("--plain", pcb)
    viol, left = _drc_counts(pcb)
    # rip-up and retry: each gap still open may take other nets' copper if, after they are
    # routed again, DRC has fewer unconnected items and no violation (else the board stays)
    tried = set()
    while left and not viol:
        gaps = [g for g in _unconnected(pcb) if tuple(g) not in tried]
        if not gaps:
            break
        a, b = gaps[0]
        tried.add((a, b))
        with tempfile.TemporaryDirectory() as tmp:
            trial = Path(tmp) / pcb.name
            for ext in (".kicad_pro", ".kicad_dru"):
                if pcb.with_suffix(ext).exists():
                    shutil.copy(pcb.with_suffix(ext), trial.with_suffix(ext))
            _self("--rip", pcb, a, b, trial)
            if not trial.exists():
                continue
            _self("--plain", trial)
            for _ in range(6):  # the ripped tracks' leftover ends (a pass takes one end off a chain)
                pcb_mod._prune_dangling_with_drc(trial)
            v2, l2 = _drc_counts(trial)
            print(f"close_gaps: rip-up trial: {left} -> {l2} unconnected, {v2} violations")
            if v2 == 0 and l2 < left:
                shutil.copy(trial, pcb)
                left = l2
                tried.clear()
    print(f"close_gaps: now {left} unconnected, {viol} violations")
    return 0


if __name__ == "__main__":
    sys.exit(main())
