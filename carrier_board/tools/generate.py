#!/usr/bin/env python3
"""Generate the Horizon Nav carrier board KiCad 9 project from tools/design.py.

    /usr/bin/python3 carrier_board/tools/generate.py            # schematic + PCB
    /usr/bin/python3 carrier_board/tools/generate.py --router ours  # without Freerouting
    /usr/bin/python3 carrier_board/tools/generate.py --sch-only # schematic only

Steps (all our own code; symbols and footprints come from the installed KiCad libraries):
 1. project symbol library lib/horizon_nav.kicad_sym (CM4 connectors, ICM-42688-P);
 2. one schematic sheet per subsystem: every symbol copied from the KiCad library into
    lib_symbols, placed on a grid, a label (local, global or power symbol) on every
    connected pin and a no-connect flag on every unused pin; a root sheet with the
    hierarchical sheet symbols;
 3. `kicad-cli sch export netlist`, then the PCB (tools/pcb.py, pcbnew Python API) from that
    netlist, so the board's footprints, paths and net names are exactly the schematic's.

Output is deterministic: UUIDs are derived from names (uuid5), parts are laid out in design
order.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import uuid
from pathlib import Path

HERE = Path(__file__).resolve().parent
BOARD_DIR = HERE.parent
sys.path.insert(0, str(HERE))

import design  # noqa: E402
from sexpr import Q, dump, find, find_all, parse, value  # noqa: E402

KICAD_SYMBOLS = Path("/usr/share/kicad/symbols")
PROJECT = "carrier_board"
LIB_NAME = "horizon_nav"
LIB_FILE = BOARD_DIR / "lib" / f"{LIB_NAME}.kicad_sym"
SCH_VERSION = 20250114
NS = uuid.UUID("5b0e0f3c-7d0a-4c1e-9a53-6f1c2d3e4a5b")
POWER_NETS = {"GND": "power:GND", "+5V": "power:+5V", "+3V3": "power:+3V3",
              "+1V8": "power:+1V8", "+3V3P": "power:+3.3VP"}
# power symbols whose body points down (GND style) rather than up
POWER_DOWN = {"power:GND"}
GRID = 1.27


CHECK: dict[Path, str] | None = None  # --check: collect output instead of writing it


def emit(path: Path, text: str) -> None:
    if CHECK is not None:
        CHECK[path] = text
    else:
        path.write_text(text)


def uid(*parts: str) -> str:
    return str(uuid.uuid5(NS, "/".join(parts)))


def snap(v: float, g: float = GRID) -> float:
    return round(round(v / g) * g, 4)


# ---------------------------------------------------------------------------------------
# Symbol libraries
_lib_cache: dict[str, list] = {}


def load_lib(name: str) -> list:
    if name not in _lib_cache:
        path = LIB_FILE if name == LIB_NAME else KICAD_SYMBOLS / f"{name}.kicad_sym"
        _lib_cache[name] = parse(path.read_text())
    return _lib_cache[name]


def lib_symbol(lib_id: str) -> list:
    """The symbol as it is embedded in a schematic: named `Lib:Name`, `extends` flattened."""
    lib, name = lib_id.split(":", 1)
    syms = {s[1]: s for s in find_all(load_lib(lib), "symbol")}
    if name not in syms:
        raise SystemExit(f"symbol {lib_id} not found in {lib}.kicad_sym")
    sym = syms[name]
    parent = value(sym, "extends")
    if parent is not None:
        base = syms[parent]
        own_props = {p[1]: p for p in find_all(sym, "property")}
        out = [e for e in base if not (isinstance(e, list) and e[0] == "property")]
        props = [own_props.pop(p[1], p) for p in find_all(base, "property")]
        props += list(own_props.values())
        # keep the flags/properties order KiCad uses: head, flags, properties, units
        head = [e for e in out if not (isinstance(e, list) and e[0] == "symbol")]
        units = [e for e in out if isinstance(e, list) and e[0] == "symbol"]
        units = [[u[0], Q(u[1].replace(parent, name, 1)), *u[2:]] for u in units]
        sym = head[:2] + [e for e in head[2:] if e[0] not in ("property",)] + props + units
        sym[1] = Q(name)
    sym = list(sym)
    sym[1] = Q(lib_id)
    return sym


def symbol_pins(sym: list, unit: int = 1) -> list[dict]:
    """Pins of one unit (plus the common unit 0), body style 1."""
    pins = []
    base = sym[1].split(":", 1)[-1]
    for u in find_all(sym, "symbol"):
        suffix = u[1][len(base):] if u[1].startswith(base) else u[1].rsplit("_", 2)[-2:]
        try:
            _, un, style = u[1].rsplit("_", 2)
            un, style = int(un), int(style)
        except ValueError:
            continue
        del suffix
        if un not in (0, unit) or style not in (0, 1):
            continue
        for p in find_all(u, "pin"):
            at = find(p, "at")
            hidden = find(p, "hide") is not None and value(p, "hide") in ("yes", None) or "hide" in p
            pins.append({
                "number": str(value(p, "number")), "name": str(value(p, "name")),
                "type": p[1], "x": float(at[1]), "y": float(at[2]), "angle": int(float(at[3])),
                "length": float(value(p, "length", 0)), "hidden": bool(hidden),
            })
    return pins


# ---------------------------------------------------------------------------------------
# Project library: the two CM4 connectors (generated) and the ICM-42688-P.
def _font(size=1.27, hide=False, justify=None):
    e = ["effects", ["font", ["size", size, size]]]
    if justify:
        e.append(["justify", *justify.split()])
    if hide:
        e.append(["hide", "yes"])
    return e


def _prop(name, val, x=0.0, y=0.0, hide=False, justify=None, angle=0):
    return ["property", Q(name), Q(val), ["at", x, y, angle], _font(hide=hide, justify=justify)]


def _cm4_symbol(which: str) -> list:
    base = 0 if which == "J1" else 100
    name = f"CM4_{which}"
    half_w = 17.78
    top = 63.5
    body = ["symbol", Q(f"{name}_0_1"),
            ["rectangle", ["start", -half_w + 2.54, top + 2.54], ["end", half_w - 2.54, top - 50 * 2.54],
             ["stroke", ["width", 0.254], ["type", "default"]], ["fill", ["type", "background"]]]]
    pins_unit = ["symbol", Q(f"{name}_1_1")]
    for n in range(1, 101):
        abs_n = base + n
        row = (n - 1) // 2
        y = round(top - row * 2.54, 4)
        left = n % 2 == 1
        x, ang = (-half_w, 0) if left else (half_w, 180)
        pins_unit.append(["pin", design.cm4_pin_type(abs_n), "line", ["at", x, y, ang], ["length", 2.54],
                          ["name", Q(f"{design.CM4_PINS[abs_n]}"), _font()],
                          ["number", Q(str(n)), _font()]])
    return ["symbol", Q(name), ["pin_names", ["offset", 1.016]], ["exclude_from_sim", "no"],
            ["in_bom", "yes"], ["on_board", "yes"],
            _prop("Reference", "J", -half_w + 2.54, top + 3.81, justify="left"),
            _prop("Value", name, half_w - 2.54, top + 3.81, justify="right"),
            _prop("Footprint", "Connector_Hirose_DF40:Hirose_DF40C-100DS-0.4V_2x50_P0.4mm", hide=True),
            _prop("Datasheet", "https://datasheets.raspberrypi.com/cm4/cm4-datasheet.pdf", hide=True),
            _prop("Description", f"Raspberry Pi Compute Module 4, module connector {which} "
                  f"(CM4 pins {base + 1}-{base + 100}); symbol pin n = CM4 pin {base}+n. "
                  "Receptacle Hirose DF40C-100DS-0.4V(51). Source: CM4 datasheet pinout.", hide=True),
            _prop("ki_keywords", "raspberry pi compute module 4 cm4 DF40", hide=True),
            body, pins_unit, ["embedded_fonts", "no"]]


def _icm42688_symbol() -> list:
    """ICM-42688-P: TDK's IIM-42652 in KiCad's Sensor_Motion has the same LGA-14 pinout
    (DS-000347 table 'Signal descriptions'); we copy it and rename."""
    src = lib_symbol("Sensor_Motion:IIM-42652")
    sym = [e for e in src]
    sym[1] = Q("ICM-42688-P")
    out = []
    for e in sym:
        if isinstance(e, list) and e[0] == "property":
            key = e[1]
            e = list(e)
            if key == "Value":
                e[2] = Q("ICM-42688-P")
            elif key == "Footprint":
                e[2] = Q("Package_LGA:LGA-14_3x2.5mm_P0.5mm_LayoutBorder3x4y")
            elif key == "Datasheet":
                e[2] = Q("https://invensense.tdk.com/wp-content/uploads/2020/04/ds-000347_icm-42688-p-datasheet.pdf")
            elif key == "Description":
                e[2] = Q("TDK ICM-42688-P 6-axis IMU, I2C/I3C/SPI, 1.71-3.6 V, LGA-14 2.5x3 mm. "
                         "Derived from KiCad Sensor_Motion:IIM-42652 (same pinout).")
        elif isinstance(e, list) and e[0] == "symbol":
            e = [e[0], Q(e[1].replace("IIM-42652", "ICM-42688-P")), *e[2:]]
        out.append(e)
    return out


def _ic_symbol(name: str, spec: dict) -> list:
    """A box symbol from a pin table (design.IC_SYMBOLS): left and right pin columns."""
    cols = {"L": [p for p in spec["pins"] if p[3] == "L"], "R": [p for p in spec["pins"] if p[3] == "R"]}
    rows = max(len(c) for c in cols.values())
    half_w, top = 10.16, snap((rows - 1) * 2.54 / 2, 2.54)
    body = ["symbol", Q(f"{name}_0_1"),
            ["rectangle", ["start", -half_w + 2.54, top + 2.54], ["end", half_w - 2.54, top - rows * 2.54],
             ["stroke", ["width", 0.254], ["type", "default"]], ["fill", ["type", "background"]]]]
    pins_unit = ["symbol", Q(f"{name}_1_1")]
    for side, col in cols.items():
        x, ang = (-half_w, 0) if side == "L" else (half_w, 180)
        for k, (num, pname, ptype, _) in enumerate(col):
            pins_unit.append(["pin", ptype, "line", ["at", x, round(top - k * 2.54, 4), ang], ["length", 2.54],
                              ["name", Q(pname), _font()], ["number", Q(num), _font()]])
    return ["symbol", Q(name), ["pin_names", ["offset", 1.016]], ["exclude_from_sim", "no"],
            ["in_bom", "yes"], ["on_board", "yes"],
            _prop("Reference", spec["ref"], -half_w + 2.54, top + 3.81, justify="left"),
            _prop("Value", name, half_w - 2.54, top + 3.81, justify="right"),
            _prop("Footprint", spec["footprint"], hide=True),
            _prop("Datasheet", spec["datasheet"], hide=True),
            _prop("Description", spec["description"], hide=True),
            body, pins_unit, ["embedded_fonts", "no"]]


def write_project_library() -> None:
    LIB_FILE.parent.mkdir(parents=True, exist_ok=True)
    lib = ["kicad_symbol_lib", ["version", 20241209], ["generator", Q("horizon_nav_generate")],
           ["generator_version", Q("9.0")], _cm4_symbol("J1"), _cm4_symbol("J2"), _icm42688_symbol(),
           *[_ic_symbol(n, spec) for n, spec in sorted(design.IC_SYMBOLS.items())]]
    emit(LIB_FILE, dump(lib) + "\n")
    _lib_cache.pop(LIB_NAME, None)


def write_lib_tables() -> None:
    """Project library tables: our library plus every KiCad library the design uses, so that
    kicad-cli needs no user configuration (CI runs with an empty home)."""
    sym_libs = sorted(({p.lib_id.split(":")[0] for _, p in design.all_parts()} | {"power"}) - {LIB_NAME})
    rows = [f'\t(lib (name "{LIB_NAME}")(type "KiCad")(uri "${{KIPRJMOD}}/lib/{LIB_NAME}.kicad_sym")'
            '(options "")(descr "Horizon Nav project symbols (see README: sources)"))']
    rows += [f'\t(lib (name "{n}")(type "KiCad")(uri "${{KICAD9_SYMBOL_DIR}}/{n}.kicad_sym")(options "")(descr ""))'
             for n in sym_libs]
    emit(BOARD_DIR / "sym-lib-table", "(sym_lib_table\n\t(version 7)\n" + "\n".join(rows) + "\n)\n")
    fp_libs = sorted({p.footprint.split(":")[0] for _, p in design.all_parts() if p.footprint})
    rows = [f'\t(lib (name "{n}")(type "KiCad")(uri "${{KICAD9_FOOTPRINT_DIR}}/{n}.pretty")(options "")(descr ""))'
            for n in fp_libs]
    emit(BOARD_DIR / "fp-lib-table", "(fp_lib_table\n\t(version 7)\n" + "\n".join(rows) + "\n)\n")


# ---------------------------------------------------------------------------------------
# Schematic sheets
PAPERS = [("A3", 420.0, 297.0), ("A2", 594.0, 420.0), ("A1", 841.0, 594.0)]


class SheetWriter:
    def __init__(self, sheet: design.Sheet, sheet_uuid: str, root_uuid: str, global_nets: set[str]):
        self.sheet = sheet
        self.sheet_uuid = sheet_uuid
        self.root_uuid = root_uuid
        self.global_nets = global_nets
        self.items: list = []
        self.lib_ids: dict[str, list] = {}
        self.pwr_count = 0

    def _instance(self, ref: str):
        return ["instances", ["project", Q(PROJECT),
                              ["path", Q(f"/{self.root_uuid}/{self.sheet_uuid}"), ["reference", Q(ref)], ["unit", 1]]]]

    def _embed(self, lib_id: str) -> list:
        if lib_id not in self.lib_ids:
            self.lib_ids[lib_id] = lib_symbol(lib_id)
        return self.lib_ids[lib_id]

    def _symbol(self, part_ref, lib_id, value_, footprint, x, y, rot=0, in_bom=True, fields=None,
                key=None, ref_pos=None, val_pos=None, hide_ref=False, hide_val=False):
        sym = self._embed(lib_id)
        key = key or part_ref
        pins = symbol_pins(sym)
        ds = next((p[2] for p in find_all(sym, "property") if p[1] == "Datasheet"), Q(""))
        desc = next((p[2] for p in find_all(sym, "property") if p[1] == "Description"), Q(""))
        rx, ry = ref_pos or (x, y - 5.08)
        vx, vy = val_pos or (x, y + 5.08)
        props = [
            _prop("Reference", part_ref, rx, ry, hide=hide_ref),
            _prop("Value", value_, vx, vy, hide=hide_val),
            _prop("Footprint", footprint, x, y, hide=True),
            _prop("Datasheet", ds, x, y, hide=True),
            _prop("Description", desc, x, y, hide=True),
        ]
        for k, v in (fields or {}).items():
            props.append(_prop(k, v, x, y, hide=True))
        item = ["symbol", ["lib_id", Q(lib_id)], ["at", x, y, rot], ["unit", 1],
                ["exclude_from_sim", "no"], ["in_bom", "yes" if in_bom else "no"], ["on_board", "yes"],
                ["dnp", "no"], ["uuid", Q(uid(self.sheet.name, "sym", key))], *props]
        seen = set()
        for p in pins:
            if p["number"] in seen:
                continue
            seen.add(p["number"])
            item.append(["pin", Q(p["number"]), ["uuid", Q(uid(self.sheet.name, "pin", key, p["number"]))]])
        item.append(self._instance(part_ref))
        self.items.append(item)
        return pins

    def _label(self, net: str, x: float, y: float, angle: int, key: str):
        just = "left" if angle in (0, 90) else "right"
        if net in design_power_nets():
            lib_id = POWER_NETS[net]
            natural = 270 if lib_id in POWER_DOWN else 90
            rot = (angle - natural) % 360
            self.pwr_count += 1
            ref = f"#PWR{self.sheet_index:02d}{self.pwr_count:03d}"
            self._symbol(ref, lib_id, net, "", x, y, rot=rot, in_bom=False, key=f"pwr/{key}",
                         ref_pos=(x, y), val_pos=self._power_value_pos(x, y, angle), hide_ref=True)
        elif net in self.global_nets:
            self.items.append(["global_label", Q(net), ["shape", "bidirectional"], ["at", x, y, angle],
                               ["fields_autoplaced", "yes"], _font(justify=just),
                               ["uuid", Q(uid(self.sheet.name, "glabel", key))],
                               ["property", Q("Intersheetrefs"), Q("${INTERSHEET_REFS}"), ["at", x, y, 0],
                                _font(hide=True, justify=just)]])
        else:
            self.items.append(["label", Q(net), ["at", x, y, angle], ["fields_autoplaced", "yes"],
                               _font(justify=f"{just} bottom"), ["uuid", Q(uid(self.sheet.name, "label", key))]])

    @staticmethod
    def _power_value_pos(x, y, angle):
        dx, dy = {0: (5.08, 0), 180: (-5.08, 0), 90: (0, -5.08), 270: (0, 5.08)}[angle]
        return (x + dx, y + dy)

    def build(self, sheet_index: int):
        self.sheet_index = sheet_index
        # layout: rows of parts, each cell sized from the symbol's pin extents
        cells = []
        for part in self.sheet.parts:
            sym = self._embed(part.lib_id)
            pins = symbol_pins(sym)
            xs = [p["x"] for p in pins] + [0]
            ys = [p["y"] for p in pins] + [0]
            longest = max((len(n or "") for n in part.pins.values()), default=4)
            lab = 3.0 + 1.0 * longest
            left = min(xs) - (lab if any(p["angle"] == 0 for p in pins) else 2.0)
            right = max(xs) + (lab if any(p["angle"] == 180 for p in pins) else 2.0)
            top = max(ys) + (lab if any(p["angle"] == 270 for p in pins) else 2.0) + 5.08
            bot = min(ys) - (lab if any(p["angle"] == 90 for p in pins) else 2.0) - 5.08
            cells.append((part, left, right, top, bot))
        for paper, pw, ph in PAPERS:
            placed = self._pack(cells, pw, ph)
            if placed is not None:
                break
        else:
            raise SystemExit(f"sheet {self.sheet.name} does not fit")
        self.paper = paper
        for part, x, y in placed:
            self._place_part(part, x, y)
        # sheet notes
        ty = 10.0
        for note in [self.sheet.title] + self.sheet.notes:
            self.items.append(["text", Q(note), ["exclude_from_sim", "no"], ["at", 12.7, snap(ph - 30 + ty), 0],
                               _font(justify="left bottom"), ["uuid", Q(uid(self.sheet.name, "note", note))]])
            ty += 3.0

    def _pack(self, cells, pw, ph):
        margin = 15.24
        x = margin
        y = margin + 5.0
        row_h = 0.0
        out = []
        for part, left, right, top, bot in cells:
            w, h = right - left, top - bot
            if x + w > pw - margin:
                x = margin
                y += row_h + 2.54
                row_h = 0.0
            ox, oy = snap(x - left, 2.54), snap(y + top, 2.54)
            out.append((part, ox, oy))
            x += w + 2.54
            row_h = max(row_h, h)
        if y + row_h > ph - 35:
            return None
        return out

    def _place_part(self, part: design.Part, x: float, y: float):
        pins = self._symbol(part.ref, part.lib_id, part.value, part.footprint, x, y, in_bom=part.in_bom,
                            fields=part.fields,
                            ref_pos=(x, y - self._extent(part, "top") - 1.27),
                            val_pos=(x, y + self._extent(part, "bot") + 1.27))
        numbers = {p["number"] for p in pins}
        missing = [n for n in part.pins if n not in numbers]
        if missing:
            raise SystemExit(f"{part.ref} ({part.lib_id}): pins {missing} not in symbol")
        cm4 = part.lib_id.startswith(f"{LIB_NAME}:CM4_")
        unlisted = sorted(numbers - set(part.pins))
        if unlisted and not cm4:
            raise SystemExit(f"{part.ref} ({part.lib_id}): pins {unlisted} not assigned in design.py")
        # one label per pin position (stacked pins share one)
        by_pos: dict[tuple, list[dict]] = {}
        for p in pins:
            by_pos.setdefault((p["x"], p["y"]), []).append(p)
        for (px, py), group in sorted(by_pos.items(), key=lambda kv: (kv[0][1], kv[0][0])):
            nets = {part.pins.get(p["number"]) for p in group}
            if len(nets) != 1:
                raise SystemExit(f"{part.ref}: stacked pins {[p['number'] for p in group]} on different nets {nets}")
            net = nets.pop()
            sx, sy = round(x + px, 4), round(y - py, 4)
            angle = (group[0]["angle"] + 180) % 360
            if net is None:
                if all(p["type"] == "no_connect" for p in group) and False:
                    continue
                self.items.append(["no_connect", ["at", sx, sy],
                                   ["uuid", Q(uid(self.sheet.name, "nc", part.ref, group[0]["number"]))]])
            else:
                self._label(net, sx, sy, angle, f"{part.ref}/{group[0]['number']}")

    def _extent(self, part, side):
        pins = symbol_pins(self._embed(part.lib_id))
        ys = [p["y"] for p in pins] + [2.54, -2.54]
        return snap(max(ys) + 2.54) if side == "top" else snap(-min(ys) + 2.54)

    def text(self) -> str:
        title = ["title_block", ["title", Q(f"Horizon Nav carrier: {self.sheet.title}")],
                 ["rev", Q("A")], ["company", Q("Horizon Nav")],
                 ["comment", 1, Q("Generated by carrier_board/tools/generate.py from tools/design.py")]]
        doc = ["kicad_sch", ["version", SCH_VERSION], ["generator", Q("eeschema")], ["generator_version", Q("9.0")],
               ["uuid", Q(uid("file", self.sheet.name))], ["paper", Q(self.paper)], title,
               ["lib_symbols", *[self.lib_ids[k] for k in sorted(self.lib_ids)]],
               *self.items, ["embedded_fonts", "no"]]
        return dump(doc) + "\n"


_power_nets: set[str] = set()


def design_power_nets() -> set[str]:
    return _power_nets


def write_schematic() -> list[tuple[design.Sheet, str]]:
    root_uuid = uid("file", "root")
    _power_nets.clear()
    _power_nets.update(POWER_NETS)
    # nets per sheet -> global labels for nets used on more than one sheet
    sheets_of: dict[str, set[str]] = {}
    pins_of: dict[str, int] = {}
    for sheet, part in design.all_parts():
        for net in part.pins.values():
            if net is not None:
                sheets_of.setdefault(net, set()).add(sheet.name)
                pins_of[net] = pins_of.get(net, 0) + 1
    lonely = sorted(n for n, c in pins_of.items() if c < 2)
    if lonely:
        raise SystemExit(f"nets with a single pin: {lonely}")
    global_nets = {n for n, s in sheets_of.items() if len(s) > 1 and n not in POWER_NETS}
    written = []
    sheet_syms = []
    for i, sheet in enumerate(design.SHEETS):
        su = uid("sheet", sheet.name)
        w = SheetWriter(sheet, su, root_uuid, global_nets)
        w.build(i + 2)
        emit(BOARD_DIR / f"{sheet.name}.kicad_sch", w.text())
        written.append((sheet, su))
        col, row = i % 4, i // 4
        x, y = 25.4 + col * 95.25, 50.8 + row * 63.5
        sheet_syms.append(["sheet", ["at", x, y], ["size", 76.2, 38.1], ["exclude_from_sim", "no"],
                           ["in_bom", "yes"], ["on_board", "yes"], ["dnp", "no"],
                           ["fields_autoplaced", "yes"], ["stroke", ["width", 0.1524], ["type", "solid"]],
                           ["fill", ["color", 0, 0, 0, 0.0]], ["uuid", Q(su)],
                           ["property", Q("Sheetname"), Q(sheet.name), ["at", x, round(y - 0.7116, 4), 0],
                            _font(justify="left bottom")],
                           ["property", Q("Sheetfile"), Q(f"{sheet.name}.kicad_sch"), ["at", x, round(y + 38.6784, 4), 0],
                            _font(justify="left top")],
                           ["instances", ["project", Q(PROJECT), ["path", Q(f"/{root_uuid}"), ["page", Q(str(i + 2))]]]]])
        sheet_syms.append(["text", Q(sheet.title), ["exclude_from_sim", "no"], ["at", x + 2.54, y + 19.05, 0],
                           _font(justify="left bottom"), ["uuid", Q(uid("roottext", sheet.name))]])
    notes = ["Horizon Nav carrier board for the Raspberry Pi CM4 (rev A).",
             "One sheet per subsystem; nets shared between sheets use global labels and power symbols.",
             "Pin map: carrier_board/pinmap.csv (checked by tests/carrier_board/test_pinmap.py).",
             "Generated by carrier_board/tools/generate.py: edit tools/design.py and regenerate."]
    texts = [["text", Q(t), ["exclude_from_sim", "no"], ["at", 25.4, 200.0 + 5.08 * k, 0], _font(justify="left bottom"),
              ["uuid", Q(uid("rootnote", str(k)))]] for k, t in enumerate(notes)]
    root = ["kicad_sch", ["version", SCH_VERSION], ["generator", Q("eeschema")], ["generator_version", Q("9.0")],
            ["uuid", Q(root_uuid)], ["paper", Q("A3")],
            ["title_block", ["title", Q("Horizon Nav carrier board")], ["rev", Q("A")], ["company", Q("Horizon Nav")],
             ["comment", 1, Q("Generated by carrier_board/tools/generate.py")]],
            ["lib_symbols"], *sheet_syms, *texts,
            ["sheet_instances", ["path", Q("/"), ["page", Q("1")]]], ["embedded_fonts", "no"]]
    emit(BOARD_DIR / f"{PROJECT}.kicad_sch", dump(root) + "\n")
    return written


def net_settings() -> dict:
    """tools/net_classes.json plus one class per impedance class of tools/impedance.py."""
    import impedance

    ns = json.loads((HERE / "net_classes.json").read_text())
    base = next(c for c in ns["classes"] if c["name"] == "Default")
    for name, c in impedance.CLASSES.items():
        ns["classes"].append({**base, "name": name, "track_width": c["width"], "diff_pair_width": c["width"],
                              "diff_pair_gap": c["gap"], "priority": len(ns["classes"])})
        ns["netclass_patterns"] += [{"netclass": name, "pattern": pat} for pat in c["patterns"]]
    return ns


# JLCPCB's published capabilities for multilayer boards, 1 oz outer copper
# (https://jlcpcb.com/capabilities/pcb-capabilities): the minimums a rev A must respect.
FAB_RULES = [
    ("JLC min track width 0.09 mm", "A.Type == 'track'", "track_width (min 0.09mm)"),
    ("JLC min copper clearance 0.09 mm", "", "clearance (min 0.09mm)"),
    ("JLC pad to track 0.1 mm", "A.Type == 'pad' && B.Type == 'track'", "clearance (min 0.1mm)"),
    ("JLC via drill >= 0.2 mm", "A.Type == 'via'", "hole_size (min 0.2mm)"),
    ("JLC via diameter >= 0.4 mm", "A.Type == 'via'", "via_diameter (min 0.4mm)"),
    ("JLC via annular ring >= 0.1 mm", "A.Type == 'via'", "annular_width (min 0.1mm)"),
    ("JLC PTH annular ring >= 0.15 mm", "A.Type == 'pad' && A.Pad_Type == 'Through-hole'",
     "annular_width (min 0.15mm)"),
    ("JLC hole to copper 0.2 mm", "", "hole_clearance (min 0.2mm)"),
    ("JLC inner-layer PTH hole to copper 0.3 mm", "A.Type == 'pad' && A.Pad_Type == 'Through-hole' && "
     "A.isPlated()", "hole_clearance (min 0.3mm)", "inner"),
    ("JLC via hole to hole 0.2 mm", "A.Type == 'via' && B.Type == 'via'", "hole_to_hole (min 0.2mm)"),
    ("JLC copper to board edge 0.3 mm", "", "edge_clearance (min 0.3mm)"),
]


def dru_text() -> str:
    """carrier_board.kicad_dru: the fab's minimums, each impedance class's width (+-0.01 mm) and
    minimum coupled gap (KiCad measures the gap of every parallel P/N piece, also where a pair
    splits to its pads, so no maximum). The skew budgets are checked by
    tests/carrier_board/test_signal_integrity.py from the PCB file (tools/lengths.py)
    and the skew budgets of tools/lengths.py (checked by KiCad's DRC as well as by the tests)."""
    import impedance

    out = ["(version 1)"]
    for rule in FAB_RULES:
        name, cond, constraint = rule[:3]
        layer = f" (layer {rule[3]})" if len(rule) > 3 else ""
        out.append(f'(rule "{name}"{layer}' + (f' (condition "{cond}")' if cond else "") + f" (constraint {constraint}))")
    for name, c in impedance.CLASSES.items():
        w, g = c["width"], c["gap"]
        out.append(f'(rule "{name} geometry" (condition "A.NetClass == \'{name}\'")\n'
                   f"  (constraint track_width (min {w - 0.01:.3f}mm) (opt {w:.3f}mm) (max {w + 0.01:.3f}mm))\n"
                   f"  (constraint diff_pair_gap (min {g - 0.01:.3f}mm) (opt {g:.3f}mm)))")
    return "\n".join(out) + "\n"


def write_project_file(sheets) -> None:
    """Project settings: ERC severities left at KiCad defaults, board design rules, net classes."""
    pro = {
        "meta": {"filename": f"{PROJECT}.kicad_pro", "version": 3},
        "board": {"design_settings": json.loads((HERE / "design_rules.json").read_text())},
        "net_settings": net_settings(),
        "schematic": {"legacy_lib_dir": "", "legacy_lib_list": []},
        "sheets": [[uid("file", "root"), "Root"]] + [[su, s.name] for s, su in sheets],
        "text_variables": {},
        "boards": [], "libraries": {"pinned_footprint_libs": [], "pinned_symbol_libs": []},
    }
    emit(BOARD_DIR / f"{PROJECT}.kicad_pro", json.dumps(pro, indent=2, sort_keys=True) + "\n")
    emit(BOARD_DIR / f"{PROJECT}.kicad_dru", dru_text())


def export_netlist(out: Path) -> None:
    subprocess.run(["kicad-cli", "sch", "export", "netlist", "--format", "kicadsexpr", "-o", str(out),
                    str(BOARD_DIR / f"{PROJECT}.kicad_sch")], check=True, capture_output=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sch-only", action="store_true")
    ap.add_argument("--no-route", action="store_true", help="PCB without the autorouter")
    ap.add_argument("--router", choices=("ours", "ours+freerouting", "freerouting"),
                    default="ours+freerouting",
                    help="ours+freerouting (default, the committed board): our router, then "
                    "Freerouting (tools/freeroute.py, Java 25) for the connections it left, free to "
                    "move the tracks of nets outside the planes and impedance classes; ours: our "
                    "router only; freerouting: our router pre-routes the DF40 escape, plane vias "
                    "and coupled pairs, Freerouting the rest (README 'Routing')")
    ap.add_argument("--passes", type=int, default=5,
                    help="Freerouting's maximum passes (5: here it gains nothing after the second)")
    ap.add_argument("--planes-power", action="store_true",
                    help="Freerouting may not route signals on the plane layers (README 'Routing': "
                    "more left open on this board, so off)")
    ap.add_argument("--check", action="store_true",
                    help="regenerate the schematic side in memory and fail if a committed file differs")
    args = ap.parse_args()
    global CHECK
    if args.check:
        CHECK = {}
    write_project_library()
    write_lib_tables()
    sheets = write_schematic()
    write_project_file(sheets)
    print(f"schematic: {len(sheets)} sheets, {len(design.all_parts())} parts")
    if CHECK is not None:
        stale = [str(p.relative_to(BOARD_DIR)) for p, t in CHECK.items() if not p.exists() or p.read_text() != t]
        if stale:
            print("stale generated files (run tools/generate.py):", " ".join(stale))
            return 1
        return 0
    if args.sch_only:
        return 0
    import pcb  # needs pcbnew (system python3)

    netlist = BOARD_DIR / "out" / "generate.net"
    netlist.parent.mkdir(exist_ok=True)
    export_netlist(netlist)
    out = BOARD_DIR / f"{PROJECT}.kicad_pcb"
    freerouting = args.router != "ours" and not args.no_route
    pairs_only = args.router == "freerouting"
    stats = pcb.build(netlist, out, route=not args.no_route, pairs_only=pairs_only)
    print(f"pcb: {len(stats['routed'])} nets routed by our router, {len(stats['unrouted'])} not: "
          f"{' '.join(sorted(stats['unrouted']))}")
    if freerouting:
        import freeroute

        fr = freeroute.route(out, args.passes, movable=args.router == "ours+freerouting",
                             planes_power=args.planes_power)
        pcb._prune_dangling_with_drc(out)
        print(f"freerouting: {fr['seconds']} s ({fr['passes']} passes max, 1 thread)")
        # what Freerouting left open: our maze router on the finished board (tools/close_gaps.py)
        subprocess.run(["/usr/bin/python3", str(Path(__file__).with_name("close_gaps.py")), str(out)], check=True)
        # the high-current nets as copper pours along their routes (tools/pours.py)
        subprocess.run(["/usr/bin/python3", str(Path(__file__).with_name("pours.py")), str(out)], check=True)
        # the pairs left uncoupled, coupled and length-matched on the finished board
        # (tools/reroute_pairs.py: it routes the ripped nets again and pours again itself)
        subprocess.run(["/usr/bin/python3", str(Path(__file__).with_name("reroute_pairs.py")), str(out)], check=True)
    if stats.get("stitch_failed"):
        print("plane vias not placed for:", " ".join(stats["stitch_failed"]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
