"""A small grid maze router for the carrier board (our own code, pcbnew Python API).

Model: a 0.2 mm grid on F.Cu and B.Cu. Every pad is rasterised, grown by clearance plus half
a track width, into `pad_owner` (the net that may enter the cell; -2 = nobody). Routed copper
goes into `trk`; a track centre may not sit next to (4-neighbourhood) another net's copper, so
two nets' track centres are >= 0.28 mm apart: with 0.127 mm tracks that leaves >= 0.15 mm
clearance. Vias (0.45/0.2 mm) take a 3x3 block on both layers and need 0.4 mm free around.

Nets on a plane (GND on In1.Cu, +5V on In2.Cu) get one via per SMD pad (a short stub);
every other net is routed pad to pad (nearest pad next, A* from all copper already on the
net). Nets are routed shortest first; there is no rip-up: what fails stays unrouted and DRC
reports it. Differential pairs are routed as two independent nets (no length/impedance
control).
"""

from __future__ import annotations

import heapq
import math

import pcbnew

G = 0.2  # grid pitch, mm
TRACK = 0.127
POWER_TRACK = 0.4
WIDE_NETS = {"/power/VBUS_IN", "/power/VIN_PROT"}
VIA_D, VIA_DRILL = 0.4, 0.2
INFLATE = 0.127 + TRACK / 2 + 0.03  # clearance + half track + slack for grid effects
EDGE = 0.5
VIA_COST = 12
MAX_EXPAND = 150_000


class Grid:
    def __init__(self, board, frame):
        self.board = board
        self.ox, self.oy, self.w, self.h = frame
        self.nx = int(round(self.w / G)) + 1
        self.ny = int(round(self.h / G)) + 1
        n = self.nx * self.ny
        self.N = n
        self.pad_owner = [[-1] * n, [-1] * n]
        self.trk = [[-1] * n, [-1] * n]
        self.pads = []  # (netcode, layers, core cells)
        e = int(math.ceil(EDGE / G))
        for L in (0, 1):
            po = self.pad_owner[L]
            for y in range(self.ny):
                for x in range(self.nx):
                    if x < e or y < e or x >= self.nx - e or y >= self.ny - e:
                        po[y * self.nx + x] = -2
        self.vias = set()
        for fp in board.GetFootprints():
            for pad in fp.Pads():
                self._add_pad(pad)
            for z in fp.Zones():  # footprint keep-out areas (e.g. under the microSD socket)
                if z.GetIsRuleArea() and (z.GetDoNotAllowTracks() or z.GetDoNotAllowVias()):
                    bb = z.GetBoundingBox()
                    layers = [L for L, lid in ((0, pcbnew.F_Cu), (1, pcbnew.B_Cu)) if z.IsOnLayer(lid)]
                    self._mark(-2, layers, pcbnew.ToMM(bb.GetLeft()), pcbnew.ToMM(bb.GetTop()),
                               pcbnew.ToMM(bb.GetRight()), pcbnew.ToMM(bb.GetBottom()), INFLATE)

    def cell(self, xmm, ymm):
        return int(round((xmm - self.ox) / G)), int(round((ymm - self.oy) / G))

    def center(self, i):
        return self.ox + (i % self.nx) * G, self.oy + (i // self.nx) * G

    def _add_pad(self, pad):
        net = pad.GetNetCode()
        name = pad.GetNetname()
        if net <= 0 or name.startswith("unconnected"):
            net = -2  # nobody may connect: a foreign obstacle for every net
        layers = [L for L, lid in ((0, pcbnew.F_Cu), (1, pcbnew.B_Cu)) if pad.IsOnLayer(lid)]
        if pad.HasHole() and not layers:
            layers = [0, 1]
        bb = pad.GetBoundingBox()
        x0, y0 = pcbnew.ToMM(bb.GetLeft()), pcbnew.ToMM(bb.GetTop())
        x1, y1 = pcbnew.ToMM(bb.GetRight()), pcbnew.ToMM(bb.GetBottom())
        if pad.HasHole():  # the hole needs clearance on every layer, even where there is no copper
            hx, hy = pcbnew.ToMM(pad.GetPosition().x), pcbnew.ToMM(pad.GetPosition().y)
            hr = pcbnew.ToMM(max(pad.GetDrillSize().x, pad.GetDrillSize().y)) / 2 + 0.25
            self._mark(-2 if net < 0 else net, [0, 1], hx - hr, hy - hr, hx + hr, hy + hr, INFLATE)
        self._mark(net, layers, x0, y0, x1, y1, INFLATE)
        core = []
        cx0, cy0 = self.cell(x0, y0)
        cx1, cy1 = self.cell(x1, y1)
        for y in range(cy0, cy1 + 1):
            for x in range(cx0, cx1 + 1):
                px, py = self.ox + x * G, self.oy + y * G
                if x0 + 0.05 <= px <= x1 - 0.05 and y0 + 0.05 <= py <= y1 - 0.05:
                    core.append(y * self.nx + x)
        if not core:
            cx, cy = self.cell(pcbnew.ToMM(pad.GetPosition().x), pcbnew.ToMM(pad.GetPosition().y))
            core = [cy * self.nx + cx]
        self.pads.append((pad, net, layers, core))

    def _mark(self, net, layers, x0, y0, x1, y1, grow):
        cx0, cy0 = self.cell(x0 - grow, y0 - grow)
        cx1, cy1 = self.cell(x1 + grow, y1 + grow)
        for L in layers:
            po = self.pad_owner[L]
            for y in range(max(cy0 - 1, 0), min(cy1 + 2, self.ny)):
                py = self.oy + y * G
                dy = max(y0 - py, 0, py - y1)
                for x in range(max(cx0 - 1, 0), min(cx1 + 2, self.nx)):
                    px = self.ox + x * G
                    dx = max(x0 - px, 0, px - x1)
                    if dx * dx + dy * dy <= grow * grow:
                        i = y * self.nx + x
                        cur = po[i]
                        if cur == -1:
                            po[i] = net
                        elif cur != net:
                            po[i] = -2

    def claim_cores(self):
        for _pad, net, layers, core in self.pads:
            if net < 0:
                continue
            for L in layers:
                for i in core:
                    self.pad_owner[L][i] = net

    # --- occupancy tests ----------------------------------------------------------------
    def free(self, L, i, net):
        po = self.pad_owner[L][i]
        if po != -1 and po != net:
            return False
        t = self.trk[L]
        nx = self.nx
        for j in (i, i - 1, i + 1, i - nx, i + nx):
            v = t[j]
            if v != -1 and v != net:
                return False
        return True

    def free_wide(self, L, i, net):
        nx = self.nx
        return all(self.free(L, j, net) for j in (i, i - 1, i + 1, i - nx, i + nx,
                                                     i - nx - 1, i - nx + 1, i + nx - 1, i + nx + 1))

    def via_ok(self, i, net):
        nx = self.nx
        x, y = i % nx, i // nx
        if x < 4 or y < 4 or x >= nx - 4 or y >= self.ny - 4:
            return False
        vias = self.vias
        for dy in range(-3, 4):
            for dx in range(-3, 4):
                if i + dy * nx + dx in vias:
                    return False
        for L in (0, 1):
            po, t = self.pad_owner[L], self.trk[L]
            for dy in range(-2, 3):
                for dx in range(-2, 3):
                    if dx * dx + dy * dy > 5:
                        continue
                    j = i + dy * nx + dx
                    p = po[j]
                    if p != -1 and (p != net or (dx * dx + dy * dy <= 1)):
                        return False
                    if t[j] != -1 and t[j] != net:
                        return False
                    if dx * dx + dy * dy <= 2:
                        for k in (j - 1, j + 1, j - nx, j + nx):
                            if t[k] != -1 and t[k] != net:
                                return False
        return True

    def occupy(self, L, i, net, wide=False):
        nx = self.nx
        cells = (i,) if not wide else (i, i - 1, i + 1, i - nx, i + nx, i - nx - 1, i - nx + 1, i + nx - 1, i + nx + 1)
        for j in cells:
            self.trk[L][j] = net

    def occupy_via(self, i, net):
        nx = self.nx
        self.vias.add(i)
        for L in (0, 1):
            for dy in (-1, 0, 1):
                for dx in (-1, 0, 1):
                    self.trk[L][i + dy * nx + dx] = net


def _astar(grid, net, sources, targets, wide):
    nx, N = grid.nx, grid.N
    free = grid.free_wide if wide else grid.free
    tx = sum(i % nx for _, i in targets) / len(targets)
    ty = sum(i // nx for _, i in targets) / len(targets)
    tset = {L * N + i for L, i in targets}

    def h(i):
        return 1.3 * (abs(i % nx - tx) + abs(i // nx - ty))

    g = {}
    came = {}
    heap = []
    for L, i in sources:
        s = L * N + i
        g[s] = 0
        came[s] = -1
        heapq.heappush(heap, (h(i), 0, s))
    expanded = 0
    while heap:
        f, gc, s = heapq.heappop(heap)
        if gc > g.get(s, 1e18):
            continue
        if s in tset:
            path = []
            while s != -1:
                path.append(divmod(s, N))
                s = came[s]
            return path[::-1]
        expanded += 1
        if expanded > MAX_EXPAND:
            return None
        L, i = divmod(s, N)
        for j in (i - 1, i + 1, i - nx, i + nx):
            sj = L * N + j
            ng = gc + 1
            if ng < g.get(sj, 1e18) and (sj in tset or free(L, j, net)):
                g[sj] = ng
                came[sj] = s
                heapq.heappush(heap, (ng + h(j), ng, sj))
        sj = (1 - L) * N + i
        ng = gc + VIA_COST
        if ng < g.get(sj, 1e18) and grid.via_ok(i, net) and free(1 - L, i, net):
            g[sj] = ng
            came[sj] = s
            heapq.heappush(heap, (ng + h(i), ng, sj))
    return None


def _emit(board, grid, netinfo, path, wide):
    """Turn a cell path into straight track segments and vias; mark the grid."""
    layer_ids = (pcbnew.F_Cu, pcbnew.B_Cu)
    width = pcbnew.FromMM(POWER_TRACK if wide else TRACK)
    net = netinfo.GetNetCode()

    def pt(i):
        x, y = grid.center(i)
        return pcbnew.VECTOR2I(pcbnew.FromMM(x), pcbnew.FromMM(y))

    run = [path[0]]
    segments = []
    for prev, cur in zip(path, path[1:]):
        if cur[0] != prev[0]:  # via
            segments.append(run)
            v = pcbnew.PCB_VIA(board)
            v.SetPosition(pt(cur[1]))
            v.SetDrill(pcbnew.FromMM(VIA_DRILL))
            v.SetWidth(pcbnew.FromMM(VIA_D))
            v.SetViaType(pcbnew.VIATYPE_THROUGH)
            v.SetLayerPair(pcbnew.F_Cu, pcbnew.B_Cu)
            v.SetNet(netinfo)
            board.Add(v)
            grid.occupy_via(cur[1], net)
            run = [cur]
        else:
            run.append(cur)
    segments.append(run)
    for run in segments:
        for L, i in run:
            grid.occupy(L, i, net, wide)
        # one segment per grid step: a later branch may join at any cell, and KiCad wants
        # track ends to meet track ends (a T onto a segment's middle counts as dangling)
        pts = [c for _, c in run]
        for a, b in zip(pts, pts[1:]):
            t = pcbnew.PCB_TRACK(board)
            t.SetStart(pt(a))
            t.SetEnd(pt(b))
            t.SetWidth(width)
            t.SetLayer(layer_ids[run[0][0]])
            t.SetNet(netinfo)
            board.Add(t)


def _stitch(board, grid, pad, net, layers, core, netinfo):
    """A short stub from an SMD pad to a via into its plane (BFS, <= 3 mm)."""
    nx = grid.nx
    L = layers[0]
    start = core[len(core) // 2]
    seen = {start: -1}
    frontier = [start]
    for _depth in range(16):
        nxt = []
        for i in frontier:
            if grid.pad_owner[L][i] != net and grid.via_ok(i, net):
                path = []
                j = i
                while j != -1:
                    path.append((L, j))
                    j = seen[j]
                path = path[::-1] + [(1 - L, i)]
                _emit(board, grid, netinfo, path, False)
                return True
            for j in (i - 1, i + 1, i - nx, i + nx):
                if j not in seen and grid.free(L, j, net):
                    seen[j] = i
                    nxt.append(j)
        frontier = nxt
    return False


def _track(board, netinfo, a, b, layer=pcbnew.F_Cu, width=TRACK):
    t = pcbnew.PCB_TRACK(board)
    t.SetStart(pcbnew.VECTOR2I(pcbnew.FromMM(a[0]), pcbnew.FromMM(a[1])))
    t.SetEnd(pcbnew.VECTOR2I(pcbnew.FromMM(b[0]), pcbnew.FromMM(b[1])))
    t.SetWidth(pcbnew.FromMM(width))
    t.SetLayer(layer)
    t.SetNet(netinfo)
    board.Add(t)


def _via(board, netinfo, x, y):
    v = pcbnew.PCB_VIA(board)
    v.SetPosition(pcbnew.VECTOR2I(pcbnew.FromMM(x), pcbnew.FromMM(y)))
    v.SetDrill(pcbnew.FromMM(VIA_DRILL))
    v.SetWidth(pcbnew.FromMM(VIA_D))
    v.SetViaType(pcbnew.VIATYPE_THROUGH)
    v.SetLayerPair(pcbnew.F_Cu, pcbnew.B_Cu)
    v.SetNet(netinfo)
    board.Add(v)


def _fanout_df40(board, grid, planes, refs=("J1", "J2")):
    """Hand-made escape for the 0.4 mm DF40 receptacles (rows along x, footprint at 0 deg).

    Plane pins: a via just past the pad end (two staggered levels where plane pins sit in
    adjacent columns). Signal pins: a straight stub out past the via rows; the router starts
    from the stub's end. Returns {pad: [grid cell]} overrides for the router."""
    override = {}
    done = set()
    for ref in refs:
        fp = board.FindFootprintByReference(ref)
        cx = pcbnew.ToMM(fp.GetPosition().x)
        cy = pcbnew.ToMM(fp.GetPosition().y)
        pads = sorted((p for p in fp.Pads() if p.GetNumber().isdigit()), key=lambda p: int(p.GetNumber()))
        level = {}
        for p in pads:
            n = int(p.GetNumber())
            prev = n - 2
            if p.GetNetname() in planes and prev in level and pads[prev - 1].GetNetname() in planes:
                level[n] = 1 - level[prev]
            else:
                level[n] = 0
        for p in pads:
            name = p.GetNetname()
            code = p.GetNetCode()
            if code <= 0 or name.startswith("unconnected"):
                continue
            n = int(p.GetNumber())
            px, py = pcbnew.ToMM(p.GetPosition().x), pcbnew.ToMM(p.GetPosition().y)
            side = 1 if py > cy else -1
            netinfo = board.FindNet(name)
            if name in planes:
                vy = py + side * (0.75 + 0.6 * level[n])
                _track(board, netinfo, (px, py), (px, vy))
                _via(board, netinfo, px, vy)
                x, y = grid.cell(px, vy)
                grid.occupy_via(y * grid.nx + x, code)
                done.add(p.m_Uuid.AsString())
            else:
                ey = py + side * 2.4
                gx, gy = grid.cell(px, ey)
                ey = grid.oy + gy * G
                _track(board, netinfo, (px, py), (px, ey))
                x0, y0 = grid.cell(px, py)
                for yy in range(min(y0, gy), max(y0, gy) + 1):
                    grid.occupy(0, yy * grid.nx + gx, code)
                override[p.m_Uuid.AsString()] = [gy * grid.nx + gx]
    return override, done


def _remove_dangling(board, planes):
    """Drop track pieces (and signal vias) left dangling by connections not completed."""
    for _ in range(50):
        board.BuildConnectivity()
        conn = board.GetConnectivity()
        dangling = [t for t in board.GetTracks()
                    if (t.Type() == pcbnew.PCB_TRACE_T or t.GetNetname() not in planes)
                    and conn.TestTrackEndpointDangling(t, False)]
        if not dangling:
            return
        for t in dangling:
            board.Remove(t)


def route_board(board, frame, planes):
    """Route what we can; returns {'routed': [...], 'unrouted': [...], 'stitch_failed': [...]}"""
    ox, oy, w, h = frame
    grid = Grid(board, (ox, oy, w, h))
    grid.claim_cores()
    override, fanned = _fanout_df40(board, grid, planes)
    grid.pads = [(p, n, ([0] if p.m_Uuid.AsString() in override else L), override.get(p.m_Uuid.AsString(), c))
                 for p, n, L, c in grid.pads]
    by_net = {}
    for pad, net, layers, core in grid.pads:
        if net >= 0:
            by_net.setdefault(net, []).append((pad, layers, core))
    names = {n: board.FindNet(n).GetNetCode() for n in planes}
    stitch_failed = []
    for pname, code in names.items():
        for pad, layers, core in by_net.get(code, []):
            if pad.HasHole() or len(layers) != 1 or pad.m_Uuid.AsString() in fanned:
                continue  # through-hole pads reach the plane themselves
            if not _stitch(board, grid, pad, code, layers, core, board.FindNet(pname)):
                stitch_failed.append(f"{pad.GetParentFootprint().GetReference()}.{pad.GetNumber()} ({pname})")
    # signal nets, shortest first
    jobs = []
    for code, pads in by_net.items():
        netinfo = board.FindNetByCode(code) if hasattr(board, "FindNetByCode") else None
        name = pads[0][0].GetNetname()
        if name in planes or len(pads) < 2:
            continue
        xs = [pcbnew.ToMM(p.GetPosition().x) for p, _, _ in pads]
        ys = [pcbnew.ToMM(p.GetPosition().y) for p, _, _ in pads]
        jobs.append((max(xs) - min(xs) + max(ys) - min(ys), name, code, pads))
    jobs.sort(key=lambda j: (j[0], j[1]))
    routed, unrouted = [], []
    for _length, name, code, pads in jobs:
        netinfo = board.FindNet(name)
        wide = name in WIDE_NETS
        # group pads already joined by copper inside a footprint (same number) as one
        tree = [(L, i) for L in pads[0][1] for i in pads[0][2]]
        remaining = pads[1:]
        ok = True
        while remaining:
            # nearest remaining pad to the first pad of the tree
            fx, fy = pcbnew.ToMM(pads[0][0].GetPosition().x), pcbnew.ToMM(pads[0][0].GetPosition().y)
            remaining.sort(key=lambda p: abs(pcbnew.ToMM(p[0].GetPosition().x) - fx) + abs(pcbnew.ToMM(p[0].GetPosition().y) - fy))
            pad, layers, core = remaining.pop(0)
            targets = [(L, i) for L in layers for i in core]
            if set(targets) & set(tree):
                continue
            path = _astar(grid, code, tree, targets, wide)
            if path is None:
                ok = False
                continue
            _emit(board, grid, netinfo, path, wide)
            tree.extend(path)
            tree.extend(targets)
        (routed if ok else unrouted).append(name)
    _remove_dangling(board, planes)
    return {"routed": routed, "unrouted": unrouted, "stitch_failed": stitch_failed}
