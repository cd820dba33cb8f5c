"""A small grid maze router for the carrier board (our own code, pcbnew Python API).

Model: a 0.2 mm grid on F.Cu and B.Cu. Every pad is rasterised, grown by clearance plus half
a track width, into `pad_owner` (the net that may enter the cell; -2 = nobody). Routed copper
goes into `trk`; a track centre may not sit next to (4-neighbourhood) another net's copper, so
two nets' track centres are >= 0.28 mm apart: with 0.127 mm tracks that leaves >= 0.15 mm
clearance. Vias (0.45/0.2 mm) take a 3x3 block on both layers and need 0.4 mm free around.

Nets on a plane (GND on In1.Cu, +5V on In2.Cu) get one via per SMD pad (a short stub; behind
long connector pads rather than in front of their tips); every other net is routed pad to pad.

Order: differential pairs first (NAME_P/NAME_N with two pads each, from the DF40 escape
stubs): a coupled A* on F.Cu for the pair's centre line, the two tracks one cell either side
(0.4 mm centre to centre = 0.127 mm tracks with a 0.273 mm gap: side by side, NOT the
net class's impedance-controlled gap), ending head-on in front of the far connector's pads,
then a short single leg to each pad. A pair that does not fit falls back to two independent
nets. Then the other nets, shortest first (A* on F.Cu/B.Cu with vias, nearest pad next);
a second pass retries what failed with a 4x search budget (and, when the first pad is
walled in, joins the other pads among themselves); finally a net that still fails next to
its routed pair partner is retried with the partner ripped up (kept only if better).
What fails stays unrouted and DRC reports it; no length matching or impedance control.
"""

from __future__ import annotations

import fnmatch
import heapq
import math
import os
import sys

import pcbnew

import impedance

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
        self.items = {}  # net -> board items emitted by the router (for rip-up)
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
                if x0 + 0.05 <= px <= x1 - 0.05 and y0 + 0.05 <= py <= y1 - 0.05 and self._inside(pad, px, py):
                    core.append(y * self.nx + x)
        if not core:
            cx, cy = self.cell(pcbnew.ToMM(pad.GetPosition().x), pcbnew.ToMM(pad.GetPosition().y))
            core = [cy * self.nx + cx]
        self.pads.append((pad, net, layers, core))

    @staticmethod
    def _inside(pad, px, py):
        """The cell centre and a track half-width around it are on the pad's copper (round and
        oval pads do not fill their bounding box)."""
        r = TRACK / 2
        for dx, dy in ((0, 0), (r, 0), (-r, 0), (0, r), (0, -r)):
            pt = pcbnew.VECTOR2I(pcbnew.FromMM(px + dx), pcbnew.FromMM(py + dy))
            if not pad.HitTest(pt, 0):
                return False
        return True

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

    def rip(self, board, net, keep):
        """Remove the router's copper of `net` (board and grid); `keep` = its fixed cells."""
        for it in self.items.pop(net, []):
            if it.Type() == pcbnew.PCB_VIA_T:
                x, y = self.cell(pcbnew.ToMM(it.GetPosition().x), pcbnew.ToMM(it.GetPosition().y))
                self.vias.discard(y * self.nx + x)
            board.Remove(it)
        for L in (0, 1):
            t = self.trk[L]
            for i in range(self.N):
                if t[i] == net:
                    t[i] = -1
        for L, i in keep:
            self.trk[L][i] = net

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


def grid_astar(nx, N, sources, targets, step_cost, via_cost, max_expand):
    """A* over the two-layer grid (cell i on layer L is state L * N + i) from ``sources`` to
    any of ``targets`` (lists of (L, i)): the path as (L, i) cells, or None past
    ``max_expand`` expansions. ``step_cost(L, j, is_target)``: the cost of entering cell j
    on layer L from a neighbour (None: blocked); ``via_cost(L, i)``: of changing layer at
    cell i from layer L (None: no via there)."""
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
        if expanded > max_expand:
            return None
        L, i = divmod(s, N)
        for j in (i - 1, i + 1, i - nx, i + nx):
            sj = L * N + j
            c = step_cost(L, j, sj in tset)
            if c is None:
                continue
            ng = gc + c
            if ng < g.get(sj, 1e18):
                g[sj] = ng
                came[sj] = s
                heapq.heappush(heap, (ng + h(j), ng, sj))
        c = via_cost(L, i)
        if c is None:
            continue
        sj = (1 - L) * N + i
        ng = gc + c
        if ng < g.get(sj, 1e18):
            g[sj] = ng
            came[sj] = s
            heapq.heappush(heap, (ng + h(i), ng, sj))
    return None


def _astar(grid, net, sources, targets, wide, max_expand=MAX_EXPAND):
    free = grid.free_wide if wide else grid.free

    def step(L, j, is_target):
        return 1 if is_target or free(L, j, net) else None

    def via(L, i):
        return VIA_COST if grid.via_ok(i, net) and free(1 - L, i, net) else None

    return grid_astar(grid.nx, grid.N, sources, targets, step, via, max_expand)


PAIR_EXPAND = 400_000
PAIR_TURN = 3
PAIR_REACH = 10  # cells (2 mm): the coupled part ends this close to the far pads' midpoint
BUMP_W, BUMP_MIN, BUMP_MAX = 4, 3, 12  # length-matching bumps: width, height range (cells)


def _pair_ok(grid, nets):
    """Centre-line cell test of a coupled pair: no pad within one cell, no other net's copper
    within two (the tracks sit one cell either side)."""
    nx = grid.nx
    po, t = grid.pad_owner[0], grid.trk[0]
    ok_cache = {}
    allowed = (-1,) + tuple(nets)

    def ok(i):
        v = ok_cache.get(i)
        if v is None:
            x, y = i % nx, i // nx
            v = 3 <= x < nx - 3 and 3 <= y < grid.ny - 3
            if v:
                v = all(po[i + dy * nx + dx] == -1 for dy in (-1, 0, 1) for dx in (-1, 0, 1))
            if v:
                v = all(t[i + dy * nx + dx] in allowed for dy in range(-2, 3) for dx in range(-2, 3)
                        if not (abs(dx) == 2 and abs(dy) == 2))
            ok_cache[i] = v
        return v

    return ok


def _pair_astar(grid, nets, start, sdir, tgt, reach=PAIR_REACH, edir=None):
    """A* for the centre line of a coupled pair on F.Cu: the two tracks run one grid cell
    either side of it (0.4 mm centre to centre, like the DF40 pin pitch). State = (cell, dir)."""
    nx = grid.nx
    deltas = ((1, 0), (-1, 0), (0, 1), (0, -1))
    steps = [dx + dy * nx for dx, dy in deltas]
    ok = _pair_ok(grid, nets)

    tx, ty = tgt

    def h(i):
        d = abs(i % nx - tx) + abs(i // nx - ty)
        return 1.2 * max(0, d - reach)

    def goal(i, d):
        return (i % nx - tx) ** 2 + (i // nx - ty) ** 2 <= reach ** 2 and (edir is None or d == edir)

    # state = (cell * 4 + direction) * 2 + (1 if the move into the cell turned): two turns in a
    # row would fold the offset tracks onto each other (P touching N), so they are not allowed
    s0 = (start * 4 + sdir) * 2
    g = {s0: 0}
    came = {s0: -1}
    heap = [(h(start), 0, s0)]
    expanded = 0
    while heap:
        f, gc, s = heapq.heappop(heap)
        if gc > g.get(s, 1e18):
            continue
        (i, d), turned = divmod(s // 2, 4), s % 2
        if goal(i, d) and gc > 0 and not turned:
            path = []
            while s != -1:
                path.append(divmod(s // 2, 4))
                s = came[s]
            return path[::-1]
        expanded += 1
        if expanded > PAIR_EXPAND:
            return None
        for nd in range(4):
            if nd == d ^ 1:
                continue
            j = i + steps[nd]
            if not ok(j):
                continue
            ng = gc + 1 + (PAIR_TURN if nd != d else 0)
            # no turn in the first 3 steps: leave the DF40 stubs straight
            if nd != d and (gc < 3 or turned):
                continue
            sj = (j * 4 + nd) * 2 + (nd != d)
            if ng < g.get(sj, 1e18):
                g[sj] = ng
                came[sj] = s
                heapq.heappush(heap, (ng + h(j), ng, sj))
    return None


def _offset_tracks(grid, cpath):
    """The two tracks of a coupled centre line: lists of cells (left, right) in order."""
    nx = grid.nx
    deltas = ((1, 0), (-1, 0), (0, 1), (0, -1))
    pts = [(i % nx, i // nx, d) for i, d in cpath]
    out = []
    for sign in (1, -1):
        corners = []
        for k, (x, y, d) in enumerate(pts):
            dx, dy = deltas[d]
            n1 = (dy * sign, -dx * sign)
            if k == len(pts) - 1:
                corners.append((x + n1[0], y + n1[1]))
                continue
            nd = pts[k + 1][2]
            if k == 0:
                corners.append((x + n1[0], y + n1[1]))
            if nd != d:
                ex, ey = deltas[nd]
                n2 = (ey * sign, -ex * sign)
                corners.append((x + n1[0] + n2[0], y + n1[1] + n2[1]))
        cells = [corners[0]]
        for (ax, ay), (bx, by) in zip(corners, corners[1:]):
            if ax != bx and ay != by:
                return None
            n = max(abs(bx - ax), abs(by - ay))
            sx = (bx > ax) - (bx < ax)
            sy = (by > ay) - (by < ay)
            for s in range(1, n + 1):
                cells.append((ax + sx * s, ay + sy * s))
        if len(set(cells)) != len(cells):
            return None  # folded back on itself
        out.append([y * nx + x for x, y in cells])
    return out


def _dbg(*a):
    """Router diagnostics on stderr with ROUTER_DEBUG=1."""
    if os.environ.get("ROUTER_DEBUG"):
        print(*a, file=sys.stderr)


def _fail(pair, why):
    _dbg("coupled pair failed:", pair[1][0][0].GetNetname(), {
        1: "no DF40 stub / far pad", 2: "stubs not adjacent", 3: "no centre line found",
        4: "offset tracks fold", 5: "stub/track mismatch", 6: "tracks touch", 7: "track not free",
        8: "a leg to the far pads failed"}.get(why, why))
    return False


def _approach(pad):
    """For an SMD pad longer than wide: (outward unit axis, half length) - outward = away from
    its footprint's centre along the pad's long axis; None for other pads."""
    if pad.HasHole():
        return None
    bb = pad.GetBoundingBox()
    w, h = pcbnew.ToMM(bb.GetWidth()), pcbnew.ToMM(bb.GetHeight())
    if max(w, h) < 1.5 * min(w, h):
        return None
    c = pad.GetParentFootprint().GetPosition()
    p = pad.GetPosition()
    if w > h:
        return ((1 if p.x > c.x else -1), 0), w / 2
    return (0, (1 if p.y > c.y else -1)), h / 2


def _clear_of(new, cells, skip, nx, gap=3):
    """True when no cell of `new` is within `gap` cells (Chebyshev) of the path's other cells."""
    for c in cells:
        if c in skip:
            continue
        cx, cy = c % nx, c // nx
        for i in new:
            if abs(i % nx - cx) < gap and abs(i // nx - cy) < gap:
                return False
    return True


def _stretch(grid, nets, cpath, extra):
    """Lengthen a coupled centre line by about `extra` mm: rectangular bumps (out k cells, along
    BUMP_W, back) on its straight runs, each adding 2 k cells to both tracks alike (the two
    turns of a bump cancel their inner/outer difference). Cells must pass the pair test."""
    nx = grid.nx
    ok = _pair_ok(grid, nets)
    steps = (1, -1, nx, -nx)
    cells = [i for i, _ in cpath]
    out = list(cpath)
    need = int(round(extra / G / 2))  # bump height cells still to add
    k = 6
    while need >= BUMP_MIN and k + BUMP_W + 6 < len(out):
        run = out[k - 3:k + BUMP_W + 4]
        d = run[0][1]
        if any(dd != d for _, dd in run):
            k += 1
            continue
        base = [i for i, _ in out[k:k + BUMP_W + 1]]
        done = False
        for side in ((2, 3) if d in (0, 1) else (0, 1)):
            h = min(need, BUMP_MAX)
            while h >= BUMP_MIN:
                up = [base[0] + steps[side] * j for j in range(1, h + 1)]
                top = [up[-1] + steps[d] * j for j in range(1, BUMP_W + 1)]
                down = [top[-1] - steps[side] * j for j in range(1, h)]
                new = up + top + down
                if all(ok(i) for i in new) and _clear_of(new, cells, {i for i, _ in run}, nx):
                    seg = [(i, side) for i in up] + [(i, d) for i in top] + [(i, side ^ 1) for i in down]
                    out = out[:k + 1] + seg + [(base[-1], side ^ 1)] + out[k + BUMP_W + 1:]
                    cells = [i for i, _ in out]
                    need -= h
                    done = True
                    break
                h -= 1
            if done:
                break
        k += (BUMP_W + 2 * h + 8) if done else 1
    return out


def _pair_legs(grid, own, far):
    """Tentatively occupy the coupled tracks, find each track's single leg to its far pad (own's
    coupled tail past the branch is dropped, in place); grid restored; None when a leg fails."""
    changed = []
    changed_set = {}

    def mark(L, i, code):
        if grid.trk[L][i] != code:
            changed.append((L, i, grid.trk[L][i]))
            changed_set.setdefault((L, i), grid.trk[L][i])
            grid.trk[L][i] = code

    for code, cells in own.items():
        for i in cells:
            mark(0, i, code)
    legs = {}
    for code, cells in list(own.items()):
        pad, layers, core = far[code]
        targets = [(L, i) for L in layers for i in core]
        path = _astar(grid, code, [(0, i) for i in cells], targets, False)
        if path is None:
            legs = None
            break
        legs[code] = path
        if path[0][0] == 0 and path[0][1] in cells:  # drop the coupled tail past the branch
            k = cells.index(path[0][1])
            for i in cells[k + 1:]:
                if (0, i) in changed_set:
                    grid.trk[0][i] = changed_set[(0, i)]
            own[code] = cells[:k + 1]
        for L, i in path:  # reserve the leg while the other one is routed
            mark(L, i, code)
    for L, i, old in reversed(changed):
        grid.trk[L][i] = old
    return legs


def _route_pair(board, grid, pa, pb, extra=0.0):
    """Route two 2-pad nets as a coupled pair from their DF40 stub ends; True when done.
    extra: mm to add to both tracks (lane-to-lane length matching), by _stretch."""
    nx = grid.nx
    (ca, pads_a), (cb, pads_b) = pa, pb
    st = {}
    far = {}
    for code, pads in ((ca, pads_a), (cb, pads_b)):
        for pad, layers, core in pads:
            if layers == [0] and len(core) == 1 and pad.GetParentFootprint().GetReference() in ("J1", "J2"):
                st[code] = core[0]
            else:
                far[code] = (pad, layers, core)
    if len(st) != 2 or len(far) != 2:
        return _fail(pa, 1)
    a, b = st[ca], st[cb]
    if a // nx != b // nx or abs(a - b) != 2:
        return _fail(pa, 2)
    mid = (a + b) // 2
    # outward direction: away from the footprint (the stub runs from the pad to here)
    fp = pads_a[0][0].GetParentFootprint() if pads_a[0][0].GetParentFootprint().GetReference() in ("J1", "J2") \
        else pads_a[1][0].GetParentFootprint()
    cy = grid.cell(pcbnew.ToMM(fp.GetPosition().x), pcbnew.ToMM(fp.GetPosition().y))[1]
    sdir = 2 if mid // nx > cy else 3
    fa, fb = far[ca][0].GetPosition(), far[cb][0].GetPosition()
    mx, my = pcbnew.ToMM(fa.x + fb.x) / 2, pcbnew.ToMM(fa.y + fb.y) / 2
    tgt = grid.cell(mx, my)
    cpath = None
    approach = _approach(far[ca][0])
    if approach is not None:  # SMD connector pads: arrive head-on, just in front of the pads
        (ux, uy), half = approach
        # in front of the pads; pads on B.Cu need room for the two legs' vias
        d = half + (1.1 if far[ca][1] == [0] else 2.2)
        edir = {(1, 0): 1, (-1, 0): 0, (0, 1): 3, (0, -1): 2}[(ux, uy)]  # travel towards the pads
        cpath = _pair_astar(grid, (ca, cb), mid, sdir, grid.cell(mx + ux * d, my + uy * d), 3, edir)
    if cpath is None:
        cpath = _pair_astar(grid, (ca, cb), mid, sdir, tgt)
    if cpath is None:
        return _fail(pa, 3)
    if extra > 0:
        cpath = _stretch(grid, (ca, cb), cpath, extra)
    tracks = _offset_tracks(grid, cpath)
    if tracks is None:
        _dbg("fold:", [(round(grid.center(i)[0], 1), round(grid.center(i)[1], 1), d) for k, (i, d) in enumerate(cpath)
                        if k == 0 or k == len(cpath) - 1 or cpath[k - 1][1] != d])
        return _fail(pa, 4)
    left, right = tracks
    if left[0] == a and right[0] == b:
        own = {ca: left, cb: right}
    elif left[0] == b and right[0] == a:
        own = {cb: left, ca: right}
    else:
        return _fail(pa, 5)
    la, lb = set(own[ca]), set(own[cb])
    for i in la:
        if i in lb or i - 1 in lb or i + 1 in lb or i - nx in lb or i + nx in lb:
            return _fail(pa, 6)
    for code, cells in own.items():
        if not all(grid.free(0, i, code) for i in cells):
            return _fail(pa, 7)
    legs = _pair_legs(grid, own, far)
    if legs is None:
        return _fail(pa, 8)
    for code, cells in own.items():
        name = (pads_a if code == ca else pads_b)[0][0].GetNetname()
        ni = board.FindNet(name)
        _emit(board, grid, ni, [(0, i) for i in cells], False, pair_width(name))
        _emit(board, grid, ni, legs[code], False, pair_width(name))
    _tune_pair(board, grid, own)
    return True


def _track_length(items) -> float:
    return sum(pcbnew.ToMM(t.GetLength()) for t in items if t.Type() == pcbnew.PCB_TRACE_T) + \
        sum(1.6 for t in items if t.Type() == pcbnew.PCB_VIA_T)


def _tune_pair(board, grid, own, tol=0.02):
    """Length-match a coupled pair: bumps on the shorter track's straight coupled runs, away
    from the partner, each bump.height <= one grid cell (adds 2 x height), cells reserved."""
    (ca, cells_a), (cb, cells_b) = own.items()
    la, lb = _track_length(grid.items.get(ca, [])), _track_length(grid.items.get(cb, []))
    if abs(la - lb) <= tol:
        return
    short, cells, other = (ca, cells_a, set(cells_b)) if la < lb else (cb, cells_b, set(cells_a))
    need = abs(la - lb)
    nx = grid.nx
    spots = []  # (start index, outward cell step) of free 4-cell straight runs
    k = 1
    while k + 4 < len(cells) and len(spots) * 2 * G < need:
        run = cells[k:k + 4]
        step = run[1] - run[0]
        if all(b - a == step for a, b in zip(run, run[1:])) and cells[k - 1] == run[0] - step \
                and cells[k + 4] == run[-1] + step:
            normal = nx if abs(step) == 1 else 1
            for out in (normal, -normal):
                if any(c + 2 * out in other or c + out in other for c in run):
                    continue
                if all(grid.free(0, c + out, short) for c in run):
                    spots.append((k, out))
                    k += 5
                    break
            else:
                k += 1
            continue
        k += 1
    if not spots:
        _dbg("pair tuning: no room", short, need)
        return
    h = min(G, need / (2 * len(spots)))
    for k, out in spots:
        _bump(board, grid, short, cells[k:k + 4], out, h)


def _bump(board, grid, net, run, out, h):
    """Replace the straight track over `run` (4 cells) by a bump `h` mm towards `out`."""
    pts = [grid.center(i) for i in run]
    ox, oy = grid.center(run[0] + out)
    dx, dy = (ox - pts[0][0]) / G * h, (oy - pts[0][1]) / G * h
    items = grid.items[net]
    on_run = {(round(x, 4), round(y, 4)) for x, y in pts}
    width, layer = None, pcbnew.F_Cu
    for t in list(items):
        if t.Type() != pcbnew.PCB_TRACE_T or t.GetLayer() != pcbnew.F_Cu:
            continue
        a = (round(pcbnew.ToMM(t.GetStart().x), 4), round(pcbnew.ToMM(t.GetStart().y), 4))
        b = (round(pcbnew.ToMM(t.GetEnd().x), 4), round(pcbnew.ToMM(t.GetEnd().y), 4))
        if a in on_run and b in on_run:
            width = pcbnew.ToMM(t.GetWidth())
            board.Remove(t)
            items.remove(t)
    netinfo = board.FindNet(net)
    (x0, y0), (x1, y1) = pts[0], pts[-1]
    corners = [(x0, y0), (x0 + dx, y0 + dy), (x1 + dx, y1 + dy), (x1, y1)]
    for a, b in zip(corners, corners[1:]):
        items.append(_track(board, netinfo, a, b, layer, width or TRACK))
    for i in run:
        grid.occupy(0, i + out, net)


def pair_width(name: str) -> float:
    """Track width of a controlled-impedance net (tools/impedance.py classes), else TRACK."""
    for c in impedance.CLASSES.values():
        if any(fnmatch.fnmatchcase(name, pat) for pat in c["patterns"]):
            return c["width"]
    return TRACK


def _emit(board, grid, netinfo, path, wide, width_mm=None):
    """Turn a cell path into straight track segments and vias; mark the grid."""
    layer_ids = (pcbnew.F_Cu, pcbnew.B_Cu)
    width = pcbnew.FromMM(width_mm or (POWER_TRACK if wide else TRACK))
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
            grid.items.setdefault(net, []).append(v)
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
            grid.items.setdefault(net, []).append(t)


def _stitch(board, grid, pad, net, layers, core, netinfo):
    """A short stub from an SMD pad to a via into its plane (BFS, <= 3 mm beyond the pad)."""
    nx = grid.nx
    L = layers[0]
    start = core[len(core) // 2]
    seen = {start: -1}
    frontier = [start]
    ap = _approach(pad)
    px, py = grid.cell(pcbnew.ToMM(pad.GetPosition().x), pcbnew.ToMM(pad.GetPosition().y))

    def behind(i):  # long pads (connectors): put the via behind the pad, not in front of its tip
        if ap is None:
            return 0
        (ux, uy), _half = ap
        return ux * (i % nx - px) + uy * (i // nx - py)

    # <= 3 mm past the pad's edge: a big pad (the coin cell's 10 mm contact) is left from its centre
    reach = 16 + int(pcbnew.ToMM(max(pad.GetSize().x, pad.GetSize().y)) / 2 / G)
    for _depth in range(reach):
        nxt = []
        cands = [i for i in frontier if grid.pad_owner[L][i] != net and grid.via_ok(i, net)]
        if cands:
            frontier = [min(cands, key=behind)]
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
    return t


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
                _track(board, netinfo, (px, py), (px, ey), width=pair_width(name))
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


def _connect(board, grid, name, code, tree, remaining, budget):
    """Join each pad in `remaining` to the net's copper `tree` (extended in place); returns the
    pads that could not be reached."""
    netinfo = board.FindNet(name)
    wide = name in WIDE_NETS
    failed = []
    for pad, layers, core in remaining:
        targets = [(L, i) for L in layers for i in core]
        if set(targets) & set(tree):
            continue
        path = _astar(grid, code, tree, targets, wide, budget)
        if path is None:
            failed.append((pad, layers, core))
            _dbg('net fail', name, pad.GetParentFootprint().GetReference(), pad.GetNumber(), budget)
            continue
        _emit(board, grid, netinfo, path, wide, None if wide else pair_width(name))
        tree.extend(path)
        tree.extend(targets)
    return failed


def _pair_priority(name: str) -> int:
    """Pairs go in the order of tools/lengths.py's interfaces (CSI-2 first: the camera's lanes
    need the straightest way), then any other pair."""
    import lengths

    for k, spec in enumerate(lengths.INTERFACES.values()):
        if name[:-2] in spec["lanes"] or name[:-2] == spec["clock"]:
            return k
    return len(lengths.INTERFACES)


def _lane_length(grid, by_name, lane):
    return (_track_length(grid.items.get(by_name[lane + "_P"][0], [])) +
            _track_length(grid.items.get(by_name[lane + "_N"][0], []))) / 2


def _match_lanes(board, grid, by_name, paired, fixed):
    """MIPI lane-to-lane matching: the coupled lanes of an interface (tools/lengths.py) shorter
    than its longest by more than half the budget are routed again with bumps (_stretch); a
    lane whose stretched route fails gets its plain route back."""
    import lengths

    for spec in lengths.INTERFACES.values():
        if not spec["lane_mm"]:
            continue
        lanes = [ln for ln in spec["lanes"] + [spec["clock"]] if ln + "_P" in paired]
        if len(lanes) < 2:
            continue
        target = max(_lane_length(grid, by_name, ln) for ln in lanes)
        for ln in lanes:
            short = target - _lane_length(grid, by_name, ln)
            if short <= spec["lane_mm"] / 2:
                continue
            p, n = by_name[ln + "_P"], by_name[ln + "_N"]
            for code, _pads in (p, n):
                grid.rip(board, code, fixed.get(code, []))
            if not _route_pair(board, grid, p, n, extra=short):
                for code, _pads in (p, n):
                    grid.rip(board, code, fixed.get(code, []))
                if not _route_pair(board, grid, p, n):
                    paired.difference_update((ln + "_P", ln + "_N"))
            _dbg("lane", ln, "short by", round(short, 2), "now", round(target - _lane_length(grid, by_name, ln), 2))


def _stitch_planes(board, grid, planes, by_net, fanned):
    """A via into its plane for every SMD pad of a plane net; returns the pads that got none."""
    failed = []
    for pname in planes:
        code = board.FindNet(pname).GetNetCode()
        for pad, layers, core in by_net.get(code, []):
            if pad.HasHole() or len(layers) != 1 or pad.m_Uuid.AsString() in fanned:
                continue  # through-hole pads reach the plane themselves
            if not _stitch(board, grid, pad, code, layers, core, board.FindNet(pname)):
                failed.append(f"{pad.GetParentFootprint().GetReference()}.{pad.GetNumber()} ({pname})")
    return failed


def _signal_jobs(by_net, planes):
    """(extent, name, code, pads) of every signal net with two pads or more, shortest first."""
    jobs = []
    for code, pads in by_net.items():
        name = pads[0][0].GetNetname()
        if name in planes or len(pads) < 2:
            continue
        xs = [pcbnew.ToMM(p.GetPosition().x) for p, _, _ in pads]
        ys = [pcbnew.ToMM(p.GetPosition().y) for p, _, _ in pads]
        jobs.append((max(xs) - min(xs) + max(ys) - min(ys), name, code, pads))
    jobs.sort(key=lambda j: (j[0], j[1]))
    return jobs


def _route_pairs(board, grid, jobs, by_name):
    """Differential pairs (NAME_P / NAME_N, two pads each) as coupled pairs on F.Cu, interface
    by interface; returns the names of the nets routed so."""
    pair_jobs = sorted(((_pair_priority(name), length), name) for length, name, _c, _p in jobs
                       if name.endswith("_P") and name[:-2] + "_N" in by_name)
    paired = set()
    for _length, pname in pair_jobs:
        nname = pname[:-2] + "_N"
        _dbg('pair', pname)
        if _route_pair(board, grid, by_name[pname], by_name[nname]):
            paired.update((pname, nname))
    return paired


def _rip_up_partners(board, grid, jobs, state, fixed):
    """Rip-up and retry: a net that still fails next to its (routed) pair partner gets the
    board first, then the partner is routed again; kept only if fewer pads stay unconnected."""
    jobs_by = {name: (code, pads) for _l, name, code, pads in jobs}

    def fresh(name, budget):
        code, pads = jobs_by[name]
        tree = [(L, i) for L in pads[0][1] for i in pads[0][2]]
        rest = sorted(pads[1:], key=lambda p: abs(p[0].GetPosition().x - pads[0][0].GetPosition().x)
                      + abs(p[0].GetPosition().y - pads[0][0].GetPosition().y))
        failed = _connect(board, grid, name, code, tree, rest, budget)
        if len(failed) >= 2:
            p0 = failed[0]
            tree2 = [(L, i) for L in p0[1] for i in p0[2]]
            failed = [p0] + _connect(board, grid, name, code, tree2, failed[1:], budget)
        return (code, tree, failed)

    for _length, name, code, pads in jobs:
        if name not in state or not state[name][2]:
            continue
        mate = name[:-2] + {"_P": "_N", "_N": "_P"}.get(name[-2:], "")
        if mate == name or mate not in state or state[mate][2]:
            continue
        before = len(state[name][2])
        for n in (name, mate):
            grid.rip(board, jobs_by[n][0], fixed.get(jobs_by[n][0], []))
        a, b = fresh(name, 4 * MAX_EXPAND), fresh(mate, 4 * MAX_EXPAND)
        if len(a[2]) + len(b[2]) < before:
            state[name], state[mate] = a, b
            continue
        for n in (name, mate):
            grid.rip(board, jobs_by[n][0], fixed.get(jobs_by[n][0], []))
        state[mate] = fresh(mate, 4 * MAX_EXPAND)
        state[name] = fresh(name, 4 * MAX_EXPAND)


def route_board(board, frame, planes, pairs_only=False):
    """Route what we can; returns {'routed': [...], 'unrouted': [...], 'stitch_failed': [...]}.
    pairs_only: DF40 escape, plane vias and the coupled differential pairs only (the rest is
    left to Freerouting, tools/freeroute.py)."""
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
    stitch_failed = _stitch_planes(board, grid, planes, by_net, fanned)
    jobs = _signal_jobs(by_net, planes)
    routed, unrouted = [], []
    fixed = {}  # cells each signal net owns before routing (DF40 escape stubs)
    for L in (0, 1):
        for i, v in enumerate(grid.trk[L]):
            if v >= 0:
                fixed.setdefault(v, []).append((L, i))
    by_name = {name: (code, pads) for _l, name, code, pads in jobs}
    paired = _route_pairs(board, grid, jobs, by_name)
    _match_lanes(board, grid, by_name, paired, fixed)
    routed = sorted(paired)
    if pairs_only:
        _remove_dangling(board, planes)
        return {"routed": routed, "unrouted": sorted(set(by_name) - paired), "stitch_failed": stitch_failed}
    state = {}
    for _length, name, code, pads in jobs:
        if name in paired:
            continue
        tree = [(L, i) for L in pads[0][1] for i in pads[0][2]]
        remaining = pads[1:]
        # nearest remaining pad to the first pad of the tree first
        fx, fy = pcbnew.ToMM(pads[0][0].GetPosition().x), pcbnew.ToMM(pads[0][0].GetPosition().y)
        remaining.sort(key=lambda p: abs(pcbnew.ToMM(p[0].GetPosition().x) - fx) + abs(pcbnew.ToMM(p[0].GetPosition().y) - fy))
        state[name] = (code, tree, _connect(board, grid, name, code, tree, remaining, MAX_EXPAND))
    # second pass: what failed gets a bigger search budget (other nets are in place by now)
    for _length, name, code, pads in jobs:
        if name in state and state[name][2]:
            code, tree, failed = state[name]
            failed = _connect(board, grid, name, code, tree, failed, 4 * MAX_EXPAND)
            if len(failed) >= 2:  # the first pad may be walled in: join the others among themselves
                p0 = failed[0]
                tree2 = [(L, i) for L in p0[1] for i in p0[2]]
                failed = [p0] + _connect(board, grid, name, code, tree2, failed[1:], 4 * MAX_EXPAND)
            state[name] = (code, tree, failed)
    _rip_up_partners(board, grid, jobs, state, fixed)
    for _length, name, code, pads in jobs:
        if name in state:
            (unrouted if state[name][2] else routed).append(name)
    _remove_dangling(board, planes)
    return {"routed": routed, "unrouted": unrouted, "stitch_failed": stitch_failed}
