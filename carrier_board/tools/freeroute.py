#!/usr/bin/env python3
"""Route carrier_board.kicad_pcb with Freerouting (a design-time tool; CI never runs it).

    /usr/bin/python3 carrier_board/tools/freeroute.py [board.kicad_pcb] [--passes N] [--movable]

Steps: fetch Freerouting 2.4.1 and its dependencies from Maven Central with `mvn` into
~/.cache/horizon-nav/freerouting (once; nothing lands in the repository), export the board
as a Specctra DSN (pcbnew.ExportSpecctraDSN; the tracks already on the board go out as fixed
wiring, or with --movable only those of the planes' and impedance classes' nets; each track
end inside a pad gets a stub to the pad centre and straight runs become one wire, so
Freerouting sees that copper as connected), run Freerouting headless with one thread and a
bounded number of passes, with no network (`unshare -rn`, a private network namespace: its
analytics cannot leave the machine), import the session (pcbnew.ImportSpecctraSES), refill
the zones and save. Prints a summary line (time, passes) for the README's router comparison.
"""

from __future__ import annotations

import argparse
import collections
import math
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

VERSION = "2.4.1"
CACHE = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "horizon-nav" / "freerouting"
JAVA = Path(os.environ.get("FREEROUTING_JAVA", "/usr/lib/jvm/temurin-25-jdk-amd64/bin/java"))
POM = f"""<project xmlns="http://maven.apache.org/POM/4.0.0">
  <modelVersion>4.0.0</modelVersion>
  <groupId>horizon-nav</groupId><artifactId>freerouting-fetch</artifactId><version>1</version>
  <dependencies><dependency><groupId>app.freerouting</groupId><artifactId>freerouting</artifactId>
    <version>{VERSION}</version></dependency></dependencies>
</project>
"""


def fetch_jars() -> Path:
    """Freerouting and its runtime dependencies (from its .pom) via Maven, cached."""
    lib = CACHE / "lib"
    if (lib / f"freerouting-{VERSION}.jar").exists():
        return lib
    CACHE.mkdir(parents=True, exist_ok=True)
    (CACHE / "pom.xml").write_text(POM)
    subprocess.run(["mvn", "-q", "-B", "dependency:copy-dependencies", "-DincludeScope=runtime",
                    f"-DoutputDirectory={lib}"], cwd=CACHE, check=True)
    return lib


# Freerouting joins a trace to a pin only where the trace ends exactly on the pin's centre
# (and to another trace only end to end): our router ends tracks anywhere inside a pad, so
# the export copy gets a stub from each such end to the pad centre (inside the pad's copper).
EXPORT = """
import sys, pcbnew
b = pcbnew.LoadBoard(sys.argv[1])
pads = {}
for fp in b.GetFootprints():
    for p in fp.Pads():
        pads.setdefault(p.GetNetCode(), []).append(p)
seen = set()
for t in [t for t in b.GetTracks() if t.GetClass() == "PCB_TRACK"]:
    for pt in (t.GetStart(), t.GetEnd()):
        for p in pads.get(t.GetNetCode(), []):
            c, lay = p.GetPosition(), t.GetLayer()
            key = (p.m_Uuid.AsString(), pt.x, pt.y)
            inside = p.IsOnLayer(lay) and p.GetEffectivePolygon(lay).Contains(pt)
            if c == pt or key in seen or not inside:
                continue
            seen.add(key)
            s = pcbnew.PCB_TRACK(b); s.SetStart(pt); s.SetEnd(c); s.SetWidth(t.GetWidth())
            s.SetLayer(lay); s.SetNet(t.GetNet()); b.Add(s)
um = lambda v: f"{v / 1000:.3f}".rstrip("0").rstrip(".")
with open(sys.argv[3], "w") as fh:
    vias = [v for v in b.GetTracks() if v.GetClass() == "PCB_VIA"]
    for p in [p for ps in pads.values() for p in ps] + vias:
        fh.write(f"{um(p.GetPosition().x)} {um(-p.GetPosition().y)}\\n")
for t in b.GetTracks():
    t.SetLocked(True)
assert pcbnew.ExportSpecctraDSN(b, sys.argv[2])
"""
WIRE = re.compile(r"^\s*\(wire \(path (\S+) (\S+)  (\S+) (\S+)  (\S+) (\S+)\)"
                  r"\(net (.*?)\)\(type fix\)\)\s*$")


def export_dsn(pcb: Path, dsn: Path, movable: bool = False, planes_power: bool = False) -> set[str]:
    """The board as a Specctra DSN with its tracks as fixed wiring, tidied for Freerouting;
    movable: only the planes' nets and the impedance classes' nets stay fixed, Freerouting may
    rip up and reroute the rest; planes_power: the plane layers as power layers (no signal
    routing there). Returns the names of the nets whose copper stays fixed."""
    centres = dsn.with_suffix(".centres")
    subprocess.run(["/usr/bin/python3", "-c", EXPORT, str(pcb), str(dsn), str(centres)], check=True)
    points = {tuple(ln.split()) for ln in centres.read_text().splitlines()}
    lines = dsn.read_text().split("\n")
    first = next(i for i, ln in enumerate(lines) if WIRE.match(ln))
    segs = [WIRE.match(ln).groups() for ln in lines if WIRE.match(ln)]
    wires = _merge_wires(segs, points)
    rest = [ln for ln in lines if not WIRE.match(ln)]
    text = "\n".join(rest[:first] + wires + rest[first:])
    fixed = set(re.findall(r"^\s*\(net (\S+)", text, re.M))
    if movable:
        fixed = _fixed_nets(text)
        def retype(m):
            return m.group(0) if m.group(1) in fixed else f"(net {m.group(1)})(type route)"

        text = re.sub(r"\(net ([^()]*?)\)\(type fix\)", retype, text)
    # planes_power: the plane layers as power layers, Freerouting routes no signal there (by
    # default it puts ~0.3 m of signal track on In1.Cu/In2.Cu, slotting the return planes);
    # vias still pass. Off by default: on this board it leaves 16 open instead of 9 (README)
    planes = set(re.findall(r"\(plane \S+ \(polygon (\S+)", text)) if planes_power else set()
    for lay in planes:
        text = re.sub(rf"(\(layer {re.escape(lay)}\s+\(type )signal\)", r"\1power)", text)
    dsn.write_text(text)
    return {n.strip('"') for n in fixed}


def _fixed_nets(text: str) -> set[str]:
    """Plane nets and the nets of every class but the plain ones (the impedance classes)."""
    fixed = set(re.findall(r"\(plane (\S+) \(polygon", text))
    for name, members in re.findall(r"\(class (\S+)((?:\s+[^\s()]+)+)", text):
        if name not in ("kicad_default", "Power"):
            fixed.update(members.split())
    return fixed


def _snap_map(points: set) -> dict:
    """KiCad writes wire ends in whole um, pin centres to 0.1 um: each rounding of an off-um
    centre maps back to the centre, else Freerouting sees a 0.5 um gap (an open connection)."""
    snap = {}
    for x, y in points:
        fx, fy = float(x), float(y)
        if not (fx.is_integer() and fy.is_integer()):
            for dx in (0, 1):
                for dy in (0, 1):
                    snap[(str(math.floor(fx) + dx), str(math.floor(fy) + dy))] = (x, y)
    return snap


def _merge_wires(segs: list, points: set) -> list[str]:
    """One DSN wire per straight run instead of one per 0.2 mm grid step (Freerouting is far
    faster with fewer items); runs break at pins, vias, corners and junctions."""
    snap = _snap_map(points)
    segs = [[lay, w, net, snap.get((x1, y1), (x1, y1)), snap.get((x2, y2), (x2, y2))]
            for lay, w, x1, y1, x2, y2, net in segs]
    ends = collections.defaultdict(list)
    for k, s in enumerate(segs):
        ends[(s[0], s[2], s[3])].append(k)
        ends[(s[0], s[2], s[4])].append(k)
    alive = [True] * len(segs)
    for lay, net, p in list(ends):
        ks = sorted({k for k in ends[(lay, net, p)] if alive[k]})
        if len(ks) != 2 or p in points or segs[ks[0]][1] != segs[ks[1]][1]:
            continue
        a, c = segs[ks[0]], segs[ks[1]]
        pa, pc = (a[4] if a[3] == p else a[3]), (c[4] if c[3] == p else c[3])
        va = (float(pa[0]) - float(p[0]), float(pa[1]) - float(p[1]))
        vc = (float(pc[0]) - float(p[0]), float(pc[1]) - float(p[1]))
        if abs(va[0] * vc[1] - va[1] * vc[0]) > 1e-6 or va[0] * vc[0] + va[1] * vc[1] >= 0:
            continue  # not a straight continuation
        a[3], a[4] = pa, pc
        alive[ks[1]] = False
        ends[(lay, net, pc)] = [ks[0] if k == ks[1] else k for k in ends[(lay, net, pc)]]
    return [f"    (wire (path {lay} {w}  {a[0]} {a[1]}  {c[0]} {c[1]})(net {net})(type fix))"
            for k, (lay, w, net, a, c) in enumerate(segs) if alive[k]]


def import_ses(pcb: Path, ses: Path, fixed: set[str]) -> None:
    """The session's wiring replaces the board's tracks except those of the fixed nets (KiCad
    keeps locked tracks; the session holds all movable wiring, but no fixed wiring)."""
    script = (
        "import sys, pcbnew\n"
        "b = pcbnew.LoadBoard(sys.argv[1]); fixed = set(open(sys.argv[3]).read().split('\\n'))\n"
        "for t in b.GetTracks(): t.SetLocked(t.GetNetname() in fixed)\n"
        "assert pcbnew.ImportSpecctraSES(b, sys.argv[2])\n"
        "for t in b.GetTracks(): t.SetLocked(False)\n"
        # KiCad gives a session via the net class's drill: 0.3 mm in a 0.4 mm Power via
        "vias = [v for v in b.GetTracks() if v.GetClass() == 'PCB_VIA']\n"
        "for v in vias:\n"
        "    w = v.GetWidth(pcbnew.F_Cu)\n"
        "    if w - v.GetDrillValue() < pcbnew.FromMM(0.2): v.SetDrill(w - pcbnew.FromMM(0.2))\n"
        "b.BuildConnectivity(); pcbnew.ZONE_FILLER(b).Fill(b.Zones())\n"
        "pcbnew.SaveBoard(sys.argv[1], b, True)\n"
    )
    names = ses.with_suffix(".fixed")
    names.write_text("\n".join(sorted(fixed)))
    subprocess.run(["/usr/bin/python3", "-c", script, str(pcb), str(ses), str(names)], check=True)


def run_freerouting(dsn: Path, ses: Path, passes: int, log: Path, fanout: bool = False,
                    timeout: str = "00:30:00") -> float:
    """Freerouting headless; its fanout stage (SMD escape vias) is off by default: on this
    board it ran for over 8 minutes without finishing, the router's passes do without it. Its
    optimizer (after the passes, until the job timeout) is off: it routes nothing more."""
    lib = fetch_jars()
    cmd = [str(JAVA), "-Djava.awt.headless=true", "-cp", f"{lib}/*", "app.freerouting.Freerouting",
           "--gui.enabled=false", "--usage_and_diagnostic_data.disable_analytics=true",
           "--api_server.enabled=false", f"--router.fanout.enabled={'true' if fanout else 'false'}",
           "--router.optimizer.enabled=false", f"--router.job_timeout={timeout}",
           "-de", str(dsn), "-do", str(ses), "-mp", str(passes), "-mt", "1"]
    if shutil.which("unshare"):
        cmd = ["unshare", "-rn", *cmd]  # no network at all, not even DNS
    t0 = time.monotonic()
    with log.open("w") as fh:
        subprocess.run(cmd, stdout=fh, stderr=subprocess.STDOUT, check=True, timeout=3600)
    if not ses.exists():
        raise SystemExit(f"Freerouting wrote no session; see {log}")
    return time.monotonic() - t0


def route(pcb: Path, passes: int = 20, movable: bool = False, planes_power: bool = False) -> dict:
    with tempfile.TemporaryDirectory(prefix="hn-freeroute-") as tmp:
        dsn, ses = Path(tmp) / "board.dsn", Path(tmp) / "board.ses"
        log = CACHE / "last-run.log"
        CACHE.mkdir(parents=True, exist_ok=True)
        fixed = export_dsn(pcb, dsn, movable, planes_power)
        seconds = run_freerouting(dsn, ses, passes, log)
        import_ses(pcb, ses, fixed)
    return {"seconds": round(seconds, 1), "passes": passes, "log": str(log)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("pcb", nargs="?", default=str(Path(__file__).resolve().parents[1] / "carrier_board.kicad_pcb"))
    ap.add_argument("--passes", type=int, default=20)
    ap.add_argument("--movable", action="store_true",
                    help="Freerouting may reroute the tracks of nets outside the planes and "
                    "impedance classes")
    ap.add_argument("--planes-power", action="store_true",
                    help="the plane layers (In1.Cu, In2.Cu) as power layers: no signal routing there")
    args = ap.parse_args()
    stats = route(Path(args.pcb), args.passes, args.movable, args.planes_power)
    print(f"freerouting {VERSION}: {stats['seconds']} s, max {stats['passes']} passes, 1 thread; log {stats['log']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
