#!/usr/bin/env python3
"""Re-route the differential pairs the first pass left uncoupled, on the finished board.

    /usr/bin/python3 carrier_board/tools/reroute_pairs.py [board.kicad_pcb] [--only LANES]
        [--reclose-only]   # only the close_gaps.py / pours.py part, on an already rerouted board

router.py couples the pairs it fits on F.Cu before anything else is routed; the rest (DSI1's
crossing, Ethernet, USB 2.0) end up as single nets. This stage works on the routed board
(--only: a comma-separated subset of the lanes, e.g. DSI1_C,USB2):
for each pair, both nets' copper is ripped up, the pair's centre line found by an A* on
router.py's 0.2 mm grid over F.Cu and B.Cu (``pair_search``: the two tracks one cell either
side, 0.4 mm centre to centre = the class width + gap; a layer change is two vias side by
side, diagonally 0.57 mm apart, so both tracks get the same via count), every other net's
ordinary copper (not pads, planes, power nets, pairs or DF40 escape stubs) passable at a
cost and ripped where the pair runs, the pair emitted, its legs to the far pads routed, P
matched to N by bumps (``tune_pair``) and, for MIPI, each lane to its longest lane by
router.py's ``_stretch`` bumps (USB 2.0: two pair segments, J2 to the USB-C and the ESD
array to the USB-C's other pins, see _jobs and _usb_links). Then close_gaps.py routes the
ripped nets again (its plain pass and rip-up trials), the dangling leftovers are pruned and
pours.py pours again.
Used by generate.py after close_gaps.py and pours.py.
"""

from __future__ import annotations

import argparse
import heapq
import subprocess
import sys
from pathlib import Path

import pcbnew

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import close_gaps as cg  # noqa: E402
import lengths  # noqa: E402
import pours  # noqa: E402
import router  # noqa: E402

G = 0.2  # router.py's pitch: the tracks one cell either side of the centre line
# this stage's grid marks other copper for the widest pair track (USB 0.18 mm)
cg.GRID, cg.TRACK = G, 0.18
RIP = 6  # cost per centre cell whose tracks would touch other nets' ordinary copper
TURN = 3
VIA_PAIR = 25  # a layer change (two vias): taken only where a pair must cross another
EXPAND = 1_500_000
STRAIGHT = 2  # straight steps between two turns (closer, the offset tracks fold)
H_WEIGHT = 1.5  # the search's heuristic weight (retried at 1.2 and 2.0: _run_job)
DIRS = ((1, 0), (-1, 0), (0, 1), (0, -1))
# (lane, far footprint); USB 2.0 in two pair segments through its ESD array U4 (see _jobs)
DSI = ["DSI1_C", "DSI1_D1", "DSI1_D0"]  # D0 last: it is the one that crosses the others
# ETH_TRD0 first (it turns inside ETH_TRD1 at the DF40), ETH_TRD2 beside the magjack's
# pins, ETH_TRD1 down their channel (RESERVE), ETH_TRD3 last
ETH = ["ETH_TRD0", "ETH_TRD2", "ETH_TRD1", "ETH_TRD3"]

_HARD = set()  # uuids of copper no rip-up may move besides close_gaps' own (see rippable)
_orig_rippable = cg.rippable


def rippable(t) -> bool:
    """close_gaps' rule, and neither a power net's copper nor a DF40 escape stub."""
    name = t.GetNetname()
    return (_orig_rippable(t) and t.GetNetClassName() != "Power" and not name.startswith("+")
            and name not in pours.NETS and t.m_Uuid.AsString() not in _HARD)


cg.rippable = rippable  # GapGrid, ViaSites and _in_the_way read it from close_gaps


def _mark_stubs(board):
    """Every track that touches a DF40 pad (the receptacles' escape) is hard."""
    pads = [p for ref in ("J1", "J2") for p in board.FindFootprintByReference(ref).Pads()]
    for t in board.GetTracks():
        if t.Type() == pcbnew.PCB_TRACE_T and t.GetLayer() == pcbnew.F_Cu:
            if any(p.GetNetCode() == t.GetNetCode() and (p.HitTest(t.GetStart(), 0) or p.HitTest(t.GetEnd(), 0))
                   for p in pads):
                _HARD.add(t.m_Uuid.AsString())


class PairGrid(cg.GapGrid):
    """close_gaps' grid (exact clearances, hard/soft copper) at router.py's 0.2 mm pitch."""

    def __init__(self, board):
        super().__init__(board, cg.FRAME)
        self.ok_memo = {}
        self.boxes = []

    def add(self, t):
        super().add(t)
        self.ok_memo = {}

    def centre(self, L, i):
        """Cost of a pair centre cell on layer L: None if its tracks (and their corners, the
        3 x 3 block) would touch a pad or fixed copper, 1 + RIP if only ordinary copper."""
        key = L * self.N + i
        c = self.ok_memo.get(key, 0)
        if c == 0:
            nx = self.nx
            x, y = i % nx, i // nx
            c = None
            if 3 <= x < nx - 3 and 3 <= y < self.ny - 3:
                cells = [i + dy * nx + dx for dy in (-1, 0, 1) for dx in (-1, 0, 1)]
                if all(self.base[L][j] == -1 for j in cells):
                    c = 1 + (RIP if any(self.pad_owner[L][j] != -1 for j in cells) else 0)
            self.ok_memo[key] = c
        return c

    def via_cost(self, i, code):
        s = self.via_site(i, code)
        return None if s == "hard" else (RIP if s else 0)


def _left(grid, d):
    """Cell offset of the left track (travel-left, as router._offset_tracks' first track)."""
    dx, dy = DIRS[d]
    return dy - dx * grid.nx


def _via_move(grid, codes, L, i, d):
    """Cost of a layer change along d from centre cell i: five cells straight, the change at
    the second; the left track's via one cell past it, the right's one before (diagonal: the
    vias 0.57 mm apart and each 0.4 mm from the other track). None where it does not fit."""
    s, n = grid.nx if d == 2 else -grid.nx if d == 3 else (1 if d == 0 else -1), _left(grid, d)
    cost = VIA_PAIR
    for k in range(1, 6):
        for lay in ((L, 1 - L) if k <= 3 else (1 - L,)):
            c = grid.centre(lay, i + k * s)
            if c is None:
                return None
            cost += c if lay != L else 0
    for cell, code in ((i + 3 * s + n, codes[0]), (i + s - n, codes[1])):
        v = grid.via_cost(cell, code)
        if v is None:
            return None
        cost += v
    return cost


def pair_search(grid, codes, start, sdir, tgt, reach, edir, tgt_layers, g0=0, layer=0):
    """A* for a coupled pair's centre line over F.Cu/B.Cu (router._pair_astar with layers and
    costs). codes = (left net, right net). State: layer, cell, direction and the straight
    steps still owed since the last turn (STRAIGHT). Returns ([(layer, cell, dir)], indices
    of the layer changes) or None."""
    nx, N = grid.nx, grid.N
    steps = [1, -1, nx, -nx]
    tx, ty = tgt

    def h(i):  # weighted (not admissible): a greedier search, a path near the cheapest
        return H_WEIGHT * max(0, abs(i % nx - tx) + abs(i // nx - ty) - reach)

    def key(L, i, d, t):
        return ((L * N + i) * 4 + d) * (STRAIGHT + 1) + t

    s0 = key(layer, start, sdir, 0)  # g0 >= 3: the first straight steps are already taken
    g, came, heap = {s0: g0}, {s0: None}, [(h(start) + g0, g0, s0)]
    for expanded in range(EXPAND):
        if not heap:
            print(f"  pair search: no way after {expanded} states")
            return None
        _f, gc, s = heapq.heappop(heap)
        if gc > g[s]:
            continue
        t, rest = s % (STRAIGHT + 1), s // (STRAIGHT + 1)
        d, rest = rest % 4, rest // 4
        L, i = divmod(rest, N)
        if t < STRAIGHT and L in tgt_layers and (edir is None or d == edir) and \
                (i % nx - tx) ** 2 + (i // nx - ty) ** 2 <= reach ** 2 and gc > 0:
            print(f"  pair search: {expanded} states, cost {gc}")
            return _unwind(came, s, N, steps)
        for sj, c in _moves(grid, codes, key, L, i, d, t, gc >= 3):
            ng = gc + c
            if ng < g.get(sj, 1e18):
                g[sj], came[sj] = ng, s
                heapq.heappush(heap, (ng + h((sj // (4 * STRAIGHT + 4)) % N), ng, sj))
    print("  pair search: budget spent")
    return None


def _moves(grid, codes, key, L, i, d, t, may_turn):
    """The search's moves from a state: a step (a turn only when no straight step is owed)
    or a layer change (five cells straight, see _via_move)."""
    steps = (1, -1, grid.nx, -grid.nx)
    out = []
    for nd in range(4):
        turn = nd != d
        if nd == d ^ 1 or (turn and (t or not may_turn)):
            continue
        c = grid.centre(L, i + steps[nd])
        if c is not None:
            out.append((key(L, i + steps[nd], nd, STRAIGHT if turn else max(0, t - 1)), c + (TURN if turn else 0)))
    if not t and may_turn:
        c = _via_move(grid, codes, L, i, d)
        if c is not None:
            out.append((key(1 - L, i + 5 * steps[d], d, 1), c + 5))
    return out


def _unwind(came, s, N, steps):
    """The search's states back to the start, the five cells of a layer change filled in."""
    states = []
    while s is not None:
        rest = s // (STRAIGHT + 1)
        states.append((rest // 4 // N, rest // 4 % N, rest % 4))
        s = came[s]
    states.reverse()
    path, changes = [states[0]], []
    for (L0, i0, d0), (L1, i1, d1) in zip(states, states[1:]):
        if L1 != L0:
            for k in range(1, 6):  # the change at the second cell (see _via_move)
                path.append((L0 if k == 1 else L1, i0 + k * steps[d1], d1))
            changes.append(len(path) - 4)
        else:
            path.append((L1, i1, d1))
    return path, changes


def pair_tracks(grid, path, changes):
    """The two tracks of a centre line as [(layer, cell)] (a via where the layer changes):
    router._offset_tracks' cells, each track switching layer at its via cell (_via_move)."""
    cells = router._offset_tracks(grid, [(i, d) for _L, i, d in path])
    if cells is None:
        return None
    out = []
    for side, track in enumerate(cells):
        switch = set()
        for k in changes:
            _L, c, d = path[k + (1 if side == 0 else -1)]
            switch.add(c + _left(grid, d) * (1 if side == 0 else -1))
        L, t = path[0][0], []
        for i in track:
            t.append((L, i))
            if i in switch:
                L = 1 - L
                t.append((L, i))
        out.append(t)
    return out


def _dir_index(ux, uy):
    return DIRS.index((ux, uy))


def _pad(board, ref, num):
    return next(p for p in board.FindFootprintByReference(ref).Pads() if p.GetNumber() == num)


def _idx(grid, x, y):
    cx, cy = grid.cell(x, y)
    return cy * grid.nx + cx


def _end(board, grid, pads):
    """How a pair meets two pads {code: pad}: (centre cell, direction away from the pads,
    reach, layers, DF40 stub ends {code: (pad xy, stub end xy)} or None)."""
    pa, pb = pads.values()
    ref = pa.GetParentFootprint().GetReference()
    xy = [(pcbnew.ToMM(p.GetPosition().x), pcbnew.ToMM(p.GetPosition().y)) for p in (pa, pb)]
    mx, my = (xy[0][0] + xy[1][0]) / 2, (xy[0][1] + xy[1][1]) / 2
    if ref in ("J1", "J2"):  # the DF40 escape: a 2.4 mm stub straight out of each pad
        side = 1 if my > pcbnew.ToMM(pa.GetParentFootprint().GetPosition().y) else -1
        ey = grid.oy + grid.cell(mx, my + side * 2.4)[1] * G
        stubs = {c: ((x, y), (x, ey)) for c, (x, y) in zip(pads, xy)}
        return _idx(grid, mx, ey), _dir_index(0, side), 0, (0,), stubs
    ap = router._approach(pa)
    if ap is None:  # through-hole pads: come within 2 mm on either layer, the legs do the rest
        return _idx(grid, mx, my), None, router.PAIR_REACH, (0, 1), None
    (ux, uy), half = ap  # SMD pads: head-on, just in front of them (or the nearest free cell)
    cell, d = _idx(grid, mx + ux * (half + 1.1), my + uy * (half + 1.1)), _dir_index(ux, uy)
    return _free_cell(grid, cell, d), d, 3, (0,), None


def _free_cell(grid, cell, d, L=0):
    """The first cell from `cell` on (further out along d, then sideways) where a pair
    centre line fits for four cells straight along d: something may stand right in front."""
    step, side = (1, -1, grid.nx, -grid.nx)[d], (grid.nx if d < 2 else 1)
    for out in range(12):
        for k in (0, 1, -1, 2, -2, 3, -3):
            c = cell + out * step + k * side
            if all(grid.centre(L, c + j * step) is not None for j in range(4)):
                return c
    return cell


DEFAULT = DSI + ETH + ["USB2"]
# the magjack's pairs whose lane order lets them arrive head-on beside their pin column:
# (dx, dy) from the P pin to the pair's end, the direction away from the pins
MAGJACK = {"ETH_TRD2": ((1.8, -1.0, 0),), "ETH_TRD1": ((-1.3, 0.1, 3),)}
# room a later pair needs, kept from the pairs routed before it: (x0, y0, x1, y1) mm;
# ETH_TRD1 comes down the 1 mm channel between the magjack's two pin columns
RESERVE = {"ETH_TRD1": (236.9, 158.0, 237.5, 172.5)}


def _at(grid, pads, spec):
    """The cell (dx, dy) mm from the first of `pads`."""
    pos = next(iter(pads.values())).GetPosition()
    return _idx(grid, pcbnew.ToMM(pos.x) + spec[0], pcbnew.ToMM(pos.y) + spec[1])


def _jobs(board):
    """(lane, {code: start pad}, {code: far pad}[, far end]) per pair segment, in routing
    order; far end: (dx, dy) from the first far pad and the direction away, where the pair
    cannot arrive head-on."""
    jobs = []

    def pads_of(lane, refs):
        out = {}
        for sfx in ("_P", "_N"):
            net = board.FindNet(lane + sfx)
            out[net.GetNetCode()] = [p for ref in refs for p in board.FindFootprintByReference(ref).Pads()
                                     if p.GetNetCode() == net.GetNetCode()]
        return out

    for lane, near, far in [(ln, "J2", "J5") for ln in DSI] + [(ln, "J1", "J10") for ln in ETH]:
        a, b = pads_of(lane, [near]), pads_of(lane, [far])
        jobs.append((lane, {c: v[0] for c, v in a.items()}, {c: v[0] for c, v in b.items()}) + MAGJACK.get(lane, ()))
    # USB 2.0: the receptacle's pins run B7 N, A6 P, A7 N, B6 P. J2 -> A7/B6 from the north
    # (P on the left heading south: the CM4's order), the ESD array U4 -> B7/A6 from the south,
    # each pair straight onto its two pins' tips (0.5 mm apart); U4 joins 1-6, 3-4 itself
    p, n = board.FindNet("USB2_P").GetNetCode(), board.FindNet("USB2_N").GetNetCode()
    j2 = pads_of("USB2", ["J2"])
    # (1.2 mm in front, not head-on's 1.7: the legs then need no via past the CC lines there)
    jobs.append(("USB2", {c: v[0] for c, v in j2.items()}, {p: _pad(board, "J11", "B6"), n: _pad(board, "J11", "A7")},
                 (-0.25, -1.2, 3)))
    # from U4's west pins (1 P, 3 N: N on the left heading west), on B.Cu beside them (J11's
    # shell tab stands in front of them on F.Cu: one via per leg), under the receptacle
    jobs.append(("USB2", {p: _pad(board, "U4", "1"), n: _pad(board, "U4", "3")},
                 {p: _pad(board, "J11", "A6"), n: _pad(board, "J11", "B7")},
                 (-0.25, 1.7, 2), (-0.4, 2.75, 1, "_N", 1)))
    return jobs


GONE = []  # removed items stay referenced until the board is saved (swig)
RIPPED = set()  # the nets whose copper a pair's corridor took


def _emit(board, grid, code, path, width):
    """Emit a [(layer, cell)] path of net `code`, the ordinary copper in its way ripped first;
    returns the new items (added to the grid as obstacles)."""
    for t in cg._in_the_way(board, grid, path, code):
        RIPPED.add(t.GetNetname())
        board.Remove(t)
        GONE.append(t)
    before = {t.m_Uuid.AsString() for t in board.GetTracks()}
    router._emit(board, grid, board.GetNetInfo().GetNetItem(code), path, False, width)
    new = [t for t in board.GetTracks() if t.m_Uuid.AsString() not in before]
    for t in new:
        grid.add(t)
    return new


def _pad_cells(grid, pad):
    uid = pad.m_Uuid.AsString()
    return next([(L, i) for L in layers for i in core]
                for p, _n, layers, core in grid.pads if p.m_Uuid.AsString() == uid)


def _sides(grid, cell, d, pads):
    """(left net, right net) of a pair leaving `cell` in direction d next to `pads`."""
    (ca, pa), (cb, _pb) = pads.items()
    dx, dy = DIRS[d]
    cx, cy = grid.center(cell)
    ax, ay = pcbnew.ToMM(pa.GetPosition().x) - cx, pcbnew.ToMM(pa.GetPosition().y) - cy
    return (ca, cb) if ax * dy - ay * dx > 0 else (cb, ca)


def _stub_start(board, grid, stubs, cell, d, width):
    """Emit the DF40 stubs; the centre line's first three cells (straight out of them)."""
    for code, (a, b) in stubs.items():
        t = router._track(board, board.GetNetInfo().GetNetItem(code), a, b, width=width)
        grid.add(t)
    step = (1, -1, grid.nx, -grid.nx)[d]
    return [(0, cell + k * step, d) for k in range(3)]


def route_job(board, grid, job, fixed=None):
    """Route one pair segment: centre line, tracks, legs, P-N tuning. Returns (centre path,
    changes, {code: track}) or None; `fixed`: a centre line to use instead of a search."""
    lane, near, far = job[:3]
    width = router.pair_width(lane + "_P")
    s_cell, s_dir, _r, _l, stubs = _end(board, grid, near)
    t_cell, t_away, reach, t_layers, _ = _end(board, grid, far)
    codes = _sides(grid, s_cell, s_dir, near)
    if len(job) > 3 and job[3]:
        t_cell, t_away, reach = _at(grid, far, job[3]), job[3][2], 3
    s_layer = 0
    if len(job) > 4:  # a given start beside the pads, which net runs on its left, its layer
        s_dir, s_layer = job[4][2], job[4][4]
        s_cell = _free_cell(grid, _at(grid, near, job[4]), s_dir, s_layer)
        codes = tuple(sorted(near, key=lambda c: near[c].GetNetname().endswith(job[4][3]), reverse=True))
    if fixed is None:
        prefix = _stub_start(board, grid, stubs, s_cell, s_dir, width) if stubs else []
        start = prefix[-1][1] + (1, -1, grid.nx, -grid.nx)[s_dir] if prefix else s_cell
        found = pair_search(grid, codes, start, s_dir, (t_cell % grid.nx, t_cell // grid.nx), reach,
                            None if t_away is None else t_away ^ 1, t_layers, 3 if prefix else 0, s_layer)
        if found is None:
            print(f"reroute_pairs: {lane}: no centre line")
            return None
        path, changes = prefix + found[0], [k + len(prefix) for k in found[1]]
    else:
        if stubs:
            _stub_start(board, grid, stubs, s_cell, s_dir, width)
        path, changes = fixed
    tracks = pair_tracks(grid, path, changes)
    bad = [(c, L, grid.center(i), grid.base[L][i]) for c, t in zip(codes, tracks or []) for L, i in t
           if grid.base[L][i] not in (-1, c)]
    if tracks is None or bad:
        print(f"reroute_pairs: {lane}: the offset tracks do not fit", tracks is None, bad[:4])
        return None
    own = dict(zip(codes, tracks))
    for c, t in own.items():
        _emit(board, grid, c, t, width)
    if not _legs(board, grid, own, far, width, 1) or (not stubs and not _legs(board, grid, own, near, width, 0)):
        print(f"reroute_pairs: {lane}: a leg to the pads failed")
        return None
    if lane != "USB2":  # (USB 2.0: once both segments and the links are in, _usb_links)
        tune_pair(board, grid, own)
    return path, changes, own


def _legs(board, grid, own, pads, width, at_end):
    """Each track's single leg between its pad and the coupled track's end (at_end) or start."""
    for code, track in own.items():
        cell = track[-1] if at_end else track[0]
        path = cg._astar_rip(grid, code, [cell], _pad_cells(grid, pads[code]))
        if path is None:
            return False
        _emit(board, grid, code, path, width)
    return True


def net_length(board, code) -> float:
    """As tools/lengths.py counts it: the tracks plus the board thickness per via."""
    items = [t for t in board.GetTracks() if t.GetNetCode() == code]
    return sum(pcbnew.ToMM(t.GetLength()) if t.Type() == pcbnew.PCB_TRACE_T else lengths.BOARD_THICKNESS
               for t in items)


def _bump_spots(grid, code, track, need):
    """Straight 4-cell runs of a track (one layer, straight on both sides) with the cells one
    step away from the partner free: where a bump fits."""
    spots, k, nx = [], 1, grid.nx
    while k + 4 < len(track) and len(spots) * 2 * G < need:
        run = track[k - 1:k + 5]
        L, step = run[0][0], run[1][1] - run[0][1]
        if any(lay != L for lay, _ in run) or any(b[1] - a[1] != step for a, b in zip(run, run[1:])):
            k += 1
            continue
        cells = [i for _, i in run[1:5]]
        for out in ((nx, -nx) if abs(step) == 1 else (1, -1)):
            if all(grid.base[L][c + out] in (-1, code) and grid.pad_owner[L][c + out] in (-1, code)
                   for c in cells):
                spots.append((L, cells, out))
                break
        k += 6 if spots and spots[-1][1] == cells else 1
    return spots


def tune_pair(board, grid, own, tol=0.02):
    """P-N matching: bumps (<= one cell high, adding twice their height) on the shorter
    track's straight runs, on the side away from its partner (router._tune_pair on layers)."""
    (ca, ta), (cb, tb) = own.items()
    need = net_length(board, ca) - net_length(board, cb)
    if abs(need) <= tol:
        return
    code, track = (cb, tb) if need > 0 else (ca, ta)
    spots = _bump_spots(grid, code, track, abs(need))
    if not spots:
        print(f"reroute_pairs: no room to tune {abs(need):.2f} mm")
        return
    h = min(G, abs(need) / (2 * len(spots)))
    for L, cells, out in spots:
        _bump(board, grid, code, L, cells, out, h)


def _bump(board, grid, code, L, run, out, h):
    """Replace the net's straight track over `run` (4 cells) by a bump `h` mm towards `out`."""
    layer = (pcbnew.F_Cu, pcbnew.B_Cu)[L]
    pts = [grid.center(i) for i in run]
    on_run = {(round(x, 3), round(y, 3)) for x, y in pts}
    width = None
    for t in [t for t in board.GetTracks() if t.GetNetCode() == code and t.Type() == pcbnew.PCB_TRACE_T
              and t.GetLayer() == layer]:
        ends = [(round(pcbnew.ToMM(p.x), 3), round(pcbnew.ToMM(p.y), 3)) for p in (t.GetStart(), t.GetEnd())]
        if all(e in on_run for e in ends):
            width = pcbnew.ToMM(t.GetWidth())
            board.Remove(t)
            GONE.append(t)
    ox, oy = grid.center(run[0] + out)
    dx, dy = (ox - pts[0][0]) / G * h, (oy - pts[0][1]) / G * h
    (x0, y0), (x1, y1) = pts[0], pts[-1]
    corners = [(x0, y0), (x0 + dx, y0 + dy), (x1 + dx, y1 + dy), (x1, y1)]
    net = board.GetNetInfo().GetNetItem(code)
    for a, b in zip(corners, corners[1:]):
        grid.add(router._track(board, net, a, b, layer, width or router.TRACK))


def _rip_nets(board, names):
    for t in [t for t in board.GetTracks() if t.GetNetname() in names]:
        board.Remove(t)
        GONE.append(t)


def _run_job(board, grid, job, fixed=None):
    """route_job, its copper taken back if it fails (the nets are then left to close_gaps)."""
    names = {job[0] + "_P", job[0] + "_N"}
    before = {t.m_Uuid.AsString() for t in board.GetTracks() if t.GetNetname() in names}
    global H_WEIGHT
    for H_WEIGHT in ((1.5, 1.2, 2.0) if fixed is None else (1.5,)):
        r = route_job(board, grid, job, fixed)
        if r is not None and _coupled(board, job[0]) >= MIN_COUPLED.get(job[0], 0.85):
            return r
        print(f"reroute_pairs: {job[0]}: not taken (heuristic weight {H_WEIGHT}"
              f"{'' if r is None else f', {_coupled(board, job[0]):.0%} coupled'})")
        for t in [t for t in board.GetTracks() if t.GetNetname() in names and t.m_Uuid.AsString() not in before]:
            board.Remove(t)
            GONE.append(t)
        boxes = grid.boxes
        grid.__init__(board)  # the failed attempt's marks cannot be taken back
        _reserve(grid, boxes)
    return None


# Coupled share below which a pair is retried with other search weights: 85 %, USB2 80 %
# (its ESD branch and pass-through are single tracks); the SI test wants 80 %.
MIN_COUPLED = {"USB2": 0.8}


def _coupled(board, lane) -> float:
    """tools/lengths.py's coupled share of the pair's P track, from the board in memory."""
    segs = {}
    for t in board.GetTracks():
        if t.Type() == pcbnew.PCB_TRACE_T and t.GetNetname() in (lane + "_P", lane + "_N"):
            a, b = t.GetStart(), t.GetEnd()
            segs.setdefault(t.GetNetname(), []).append(lengths.Seg(
                pcbnew.ToMM(a.x), pcbnew.ToMM(a.y), pcbnew.ToMM(b.x), pcbnew.ToMM(b.y),
                pcbnew.ToMM(t.GetWidth()), board.GetLayerName(t.GetLayer())))
    return lengths.coupled_fraction(segs.get(lane + "_P", []), segs.get(lane + "_N", []), 0.4)


def _lane_length(board, lane):
    return sum(net_length(board, board.FindNet(lane + s).GetNetCode()) for s in ("_P", "_N")) / 2


def match_lanes(board, jobs, done):
    """DSI1: all lanes ripped and routed again in the same order along their own centre lines,
    a lane shorter than the longest by more than a quarter of the 1.0 mm budget stretched by
    router._stretch's bumps (F.Cu lanes; the other lanes' tracks reserved so no bump takes
    their room)."""
    lanes = [ln for ln in DSI if ln in done]
    lens = {ln: _lane_length(board, ln) for ln in lanes}
    if len(lanes) < 2 or max(lens.values()) - min(lens.values()) <= 0.25:
        return
    target = max(lens.values())
    _rip_nets(board, {ln + s for ln in lanes for s in ("_P", "_N")})
    grid = PairGrid(board)
    for ln in lanes:
        for code, track in done[ln][2].items():
            for L, i in track:  # with a cell's margin: _stretch's test skips the diagonals
                for j in (i, i - 1, i + 1, i - grid.nx, i + grid.nx):
                    grid.trk[L][j] = code
    for ln in lanes:
        path, changes, own = done[ln]
        job = next(j for j in jobs if j[0] == ln)
        plain = (path, changes)
        if target - lens[ln] > 0.25:
            path, changes = _stretch(grid, tuple(own), path, changes, target - lens[ln])
        r = _run_job(board, grid, job, (path, changes))
        if r is None and path is not plain[0]:  # the stretched line did not fit: the plain one
            r = _run_job(board, grid, job, plain)
        done[ln] = r
        print(f"reroute_pairs: {ln} was {target - lens[ln]:.2f} mm short, now {target - _lane_length(board, ln):.2f}")


def _stretch(grid, codes, path, changes, extra):
    """router._stretch on the centre line's F.Cu runs between layer changes, longest first,
    until `extra` mm is added (its bumps test F.Cu only); the later changes' indices shifted
    by the cells each adds (every centre cell added lengthens both tracks by one cell)."""
    tried = set()
    while extra > 0.25:
        cuts = [-4] + sorted(changes) + [len(path) + 1]
        runs = [(b - a, a + 4, b - 2) for a, b in zip(cuts, cuts[1:])]
        runs = [(n, a, b) for n, a, b in runs if b - a > 20 and path[a][0] == 0 and path[a][1] not in tried]
        if not runs:
            break
        _n, a, b = max(runs)
        tried.add(path[a][1])
        longer = router._stretch(grid, codes, [(i, d) for _L, i, d in path[a:b]], extra)
        added = len(longer) - (b - a)
        path = path[:a] + [(0, i, d) for i, d in longer] + path[b:]
        changes = [k + added if k >= b else k for k in changes]
        extra -= added * G
    return path, changes


def _reserve(grid, boxes):
    """Block the cells of `boxes` on both layers for the pairs routed now (pads, tracks, vias)."""
    grid.boxes = boxes
    for x0, y0, x1, y1 in boxes:
        (cx0, cy0), (cx1, cy1) = grid.cell(x0, y0), grid.cell(x1, y1)
        for y in range(cy0, cy1 + 1):
            for x in range(cx0, cx1 + 1):
                for L in (0, 1):
                    grid.base[L][y * grid.nx + x] = grid.pad_owner[L][y * grid.nx + x] = -2
    grid.ok_memo = {}


def _usb_links(board, grid):
    """What the two USB pairs leave: U4 passes each line through under its body (pin 1 to 6,
    3 to 4, straight; any ordinary copper across ripped), and the receptacle's two halves are
    joined, B6 to A6 under A7's tip, B7 to A7 over A6's (close_gaps' A*, pad to pad)."""
    width = router.pair_width("USB2_P")
    for a, b in (("1", "6"), ("3", "4")):
        pa, pb = _pad(board, "U4", a), _pad(board, "U4", b)
        ends = [(pcbnew.ToMM(q.GetPosition().x), pcbnew.ToMM(q.GetPosition().y)) for q in (pa, pb)]
        for t in _across(board, pa.GetNetCode(), ends, width):
            RIPPED.add(t.GetNetname())
            board.Remove(t)
            GONE.append(t)
        grid.add(router._track(board, pa.GetNet(), *ends, width=width))
    for a, b in (("B6", "A6"), ("B7", "A7")):
        pa, pb = _pad(board, "J11", a), _pad(board, "J11", b)
        path = cg._astar_rip(grid, pa.GetNetCode(), _pad_cells(grid, pa), _pad_cells(grid, pb))
        if path is None:
            print(f"reroute_pairs: USB2: no way from J11.{a} to {b}")
            continue
        _emit(board, grid, pa.GetNetCode(), path, width)


def _across(board, code, ends, width):
    """Ordinary F.Cu tracks and vias of other nets within clearance of a straight track."""
    (ax, ay), (bx, by) = ends
    pts = [(ax + (bx - ax) * k / 40, ay + (by - ay) * k / 40) for k in range(41)]
    out = []
    for t in board.GetTracks():
        if t.GetNetCode() == code or not rippable(t) or not t.IsOnLayer(pcbnew.F_Cu):
            continue
        if t.Type() == pcbnew.PCB_VIA_T:
            q = t.GetPosition()
            seg, half = (pcbnew.ToMM(q.x), pcbnew.ToMM(q.y)) * 2, pcbnew.ToMM(t.GetWidth(pcbnew.F_Cu)) / 2
        else:
            seg = (pcbnew.ToMM(t.GetStart().x), pcbnew.ToMM(t.GetStart().y),
                   pcbnew.ToMM(t.GetEnd().x), pcbnew.ToMM(t.GetEnd().y))
            half = pcbnew.ToMM(t.GetWidth()) / 2
        if any(cg._seg_dist(x, y, *seg)[0] < half + width / 2 + cg.CLEAR for x, y in pts):
            out.append(t)
    return out


def reroute(pcb: Path, lanes) -> dict:
    """Rip up and route the given pairs on the board (saved in place); returns the results."""
    board = pcbnew.LoadBoard(str(pcb))
    jobs = [j for j in _jobs(board) if j[0] in lanes]
    _rip_nets(board, {ln + s for ln in lanes for s in ("_P", "_N")})
    _mark_stubs(board)
    grid = PairGrid(board)
    done = {}
    for k, job in enumerate(jobs):
        print(f"reroute_pairs: {job[0]}")
        later = {j[0] for j in jobs[k + 1:]}
        boxes = [box for ln, box in RESERVE.items() if ln in later]
        _reserve(grid, boxes)
        r = _run_job(board, grid, job)
        if boxes:  # the reservation cannot be taken back cell by cell: a fresh grid
            grid = PairGrid(board)
        if r is not None:
            done.setdefault(job[0], r)
        if job[0] in DSI and (k + 1 == len(jobs) or jobs[k + 1][0] not in DSI):
            # before anything else is routed: the lanes go back along their own lines
            match_lanes(board, jobs, done)
            grid = PairGrid(board)
    if "USB2" in done:
        _usb_links(board, grid)
        tune_pair(board, grid, done["USB2"][2])
    board.BuildConnectivity()
    pcbnew.SaveBoard(str(pcb), board, True)
    print(f"reroute_pairs: routed {sorted(done)}; ripped {len(RIPPED)} nets: {' '.join(sorted(RIPPED))}")
    return done


def _self(*args) -> None:
    subprocess.run(["/usr/bin/python3", str(Path(__file__).resolve()), *map(str, args)], check=True)


def main() -> int:
    if sys.argv[1:2] == ["--route"]:  # internal: the pairs, in a fresh process
        reroute(Path(sys.argv[2]), sys.argv[3].split(","))
        return 0
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("pcb", nargs="?", type=Path, default=HERE.parent / "carrier_board.kicad_pcb",
                    help="the routed board (default: the committed one)")
    ap.add_argument("--only", help="comma-separated lanes, e.g. DSI1_C,USB2 (default: "
                    + ",".join(DEFAULT) + ")")
    ap.add_argument("--reclose-only", action="store_true",
                    help="only close_gaps.py and pours.py, on an already rerouted board")
    args = ap.parse_args()
    if not args.pcb.is_file():
        ap.error(f"{args.pcb}: no such board file (give a .kicad_pcb routed by generate.py)")
    only = args.only.split(",") if args.only else DEFAULT
    unknown = sorted(set(only) - set(DEFAULT))
    if unknown:
        ap.error(f"--only: unknown lanes {', '.join(unknown)}; known: {', '.join(DEFAULT)}")
    if not args.reclose_only:
        _self("--route", args.pcb, ",".join(only))
    reclose(args.pcb)
    return 0


def reclose(pcb: Path) -> None:
    """The ripped nets routed again by close_gaps.py: their leftover ends pruned first (a
    dangling end is a DRC violation, and close_gaps tries no rip-up while there is one), its
    plain pass, the ends it left pruned, then its whole run (plain pass and rip-up trials);
    last the pours again (their zones follow the routes)."""
    import pcb as pcb_mod

    cg._self("--prune", pcb)
    cg._self("--plain", pcb)
    cg._self("--prune", pcb)
    pcb_mod._prune_dangling_with_drc(pcb)
    subprocess.run(["/usr/bin/python3", str(HERE / "close_gaps.py"), str(pcb)], check=True)
    pcb_mod._prune_dangling_with_drc(pcb)
    subprocess.run(["/usr/bin/python3", str(HERE / "pours.py"), str(pcb)], check=True)


if __name__ == "__main__":
    sys.exit(main())
