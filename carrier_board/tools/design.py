"""Horizon Nav carrier board: the design as data (our own description, read by generate.py).

Each sheet is a list of parts. A part names its KiCad symbol (lib_id), footprint, value and
the net on each symbol pin (pin number -> net name). A pin mapped to NC gets a no-connect
flag; every pin of every part must be listed (generate.py checks), except on the two CM4
connectors, where unlisted pins are no-connects.

Net naming: GPIO nets carry the `signal` name of carrier_board/pinmap.csv. Power nets:
GND, +5V (after the protection), +3V3 (the CM4's 3.3 V output), +1V8 (CM4 output),
+3V3P (our peripheral LDO: camera, display logic).

Pin facts: Raspberry Pi CM4 datasheet, chapter "Pinout" (absolute pin numbers 1..200;
1..100 on the module's J1 connector, 101..200 on J2). Connector pinouts: Raspberry Pi
camera/display FPC conventions; ICM-42688-P: TDK datasheet DS-000347.
"""

from __future__ import annotations

from dataclasses import dataclass, field

NC = None  # a pin left unconnected (no-connect flag)

# ---------------------------------------------------------------------------------------
# CM4 pin names (datasheet table), absolute numbering.
_CM4 = """
1 GND|2 GND|3 Ethernet_Pair3_P|4 Ethernet_Pair1_P|5 Ethernet_Pair3_N|6 Ethernet_Pair1_N|7 GND|8 GND
9 Ethernet_Pair2_N|10 Ethernet_Pair0_N|11 Ethernet_Pair2_P|12 Ethernet_Pair0_P|13 GND|14 GND
15 Ethernet_nLED3|16 Ethernet_SYNC_IN|17 Ethernet_nLED2|18 Ethernet_SYNC_OUT|19 Ethernet_nLED1
20 EEPROM_nWP|21 Pi_nLED_Activity|22 GND|23 GND|24 GPIO26|25 GPIO21|26 GPIO19|27 GPIO20|28 GPIO13
29 GPIO16|30 GPIO6|31 GPIO12|32 GND|33 GND|34 GPIO5|35 ID_SC|36 ID_SD|37 GPIO7|38 GPIO11|39 GPIO8
40 GPIO9|41 GPIO25|42 GND|43 GND|44 GPIO10|45 GPIO24|46 GPIO22|47 GPIO23|48 GPIO27|49 GPIO18
50 GPIO17|51 GPIO15|52 GND|53 GND|54 GPIO4|55 GPIO14|56 GPIO3|57 SD_CLK|58 GPIO2|59 GND|60 GND
61 SD_DAT3|62 SD_CMD|63 SD_DAT0|64 SD_DAT5|65 GND|66 GND|67 SD_DAT1|68 SD_DAT4|69 SD_DAT2
70 SD_DAT7|71 GND|72 SD_DAT6|73 SD_VDD_Override|74 GND|75 SD_PWR_ON|76 Reserved|77 +5V_IN
78 GPIO_VREF|79 +5V_IN|80 SCL0|81 +5V_IN|82 SDA0|83 +5V_IN|84 +3V3_OUT|85 +5V_IN|86 +3V3_OUT
87 +5V_IN|88 +1V8_OUT|89 WL_nDisable|90 +1V8_OUT|91 BT_nDisable|92 RUN_PG|93 nRPIBOOT
94 AnalogIP1|95 PI_LED_nPWR|96 AnalogIP0|97 Camera_GPIO|98 GND|99 GLOBAL_EN|100 nEXTRST
101 USB_OTG_ID|102 PCIe_CLK_nREQ|103 USB_N|104 Reserved|105 USB_P|106 Reserved|107 GND|108 GND
109 PCIe_nRST|110 PCIe_CLK_P|111 VDAC_COMP|112 PCIe_CLK_N|113 GND|114 GND|115 CAM1_D0_N
116 PCIe_RX_P|117 CAM1_D0_P|118 PCIe_RX_N|119 GND|120 GND|121 CAM1_D1_N|122 PCIe_TX_P
123 CAM1_D1_P|124 PCIe_TX_N|125 GND|126 GND|127 CAM1_C_N|128 CAM0_D0_N|129 CAM1_C_P|130 CAM0_D0_P
131 GND|132 GND|133 CAM1_D2_N|134 CAM0_D1_N|135 CAM1_D2_P|136 CAM0_D1_P|137 GND|138 GND
139 CAM1_D3_N|140 CAM0_C_N|141 CAM1_D3_P|142 CAM0_C_P|143 HDMI1_HOTPLUG|144 GND|145 HDMI1_SDA
146 HDMI1_TX2_P|147 HDMI1_SCL|148 HDMI1_TX2_N|149 HDMI1_CEC|150 GND|151 HDMI0_CEC|152 HDMI1_TX1_P
153 HDMI0_HOTPLUG|154 HDMI1_TX1_N|155 GND|156 GND|157 DSI0_D0_N|158 HDMI1_TX0_P|159 DSI0_D0_P
160 HDMI1_TX0_N|161 GND|162 GND|163 DSI0_D1_N|164 HDMI1_CLK_P|165 DSI0_D1_P|166 HDMI1_CLK_N
167 GND|168 GND|169 DSI0_C_N|170 HDMI0_TX2_P|171 DSI0_C_P|172 HDMI0_TX2_N|173 GND|174 GND
175 DSI1_D0_N|176 HDMI0_TX1_P|177 DSI1_D0_P|178 HDMI0_TX1_N|179 GND|180 GND|181 DSI1_D1_N
182 HDMI0_TX0_P|183 DSI1_D1_P|184 HDMI0_TX0_N|185 GND|186 GND|187 DSI1_C_N|188 HDMI0_CLK_P
189 DSI1_C_P|190 HDMI0_CLK_N|191 GND|192 GND|193 DSI1_D2_N|194 DSI1_D3_N|195 DSI1_D2_P
196 DSI1_D3_P|197 GND|198 GND|199 HDMI0_SDA|200 HDMI0_SCL
"""
CM4_PINS: dict[int, str] = {}
for _line in _CM4.strip().splitlines():
    for _item in _line.split("|"):
        _n, _name = _item.split(" ", 1)
        CM4_PINS[int(_n)] = _name
assert sorted(CM4_PINS) == list(range(1, 201)), "CM4 pin table incomplete"

# Which CM4 pin carries which carrier net (absolute pin numbers). GND/+5V pins are added
# below from the pin names. Everything else on the connectors is a no-connect.
CM4_NETS: dict[int, str] = {
    # Ethernet (BCM54210PE PHY on the module) -> magjack
    12: "ETH_TRD0_P", 10: "ETH_TRD0_N", 4: "ETH_TRD1_P", 6: "ETH_TRD1_N",
    11: "ETH_TRD2_P", 9: "ETH_TRD2_N", 3: "ETH_TRD3_P", 5: "ETH_TRD3_N",
    15: "ETH_nLED3", 19: "ETH_nLED1",
    21: "nLED_ACT",
    # GPIO (BCM numbers fixed by pinmap.csv)
    50: "BUTTON_LOCATE", 48: "LED_STATUS", 47: "LED_ERROR", 46: "BUZZER", 45: "IMU_INT1",
    58: "I2C1_SDA", 56: "I2C1_SCL", 55: "GNSS_TXD", 51: "GNSS_RXD", 49: "GNSS_PPS",
    # microSD (CM4 Lite boots from it)
    57: "SD_CLK", 62: "SD_CMD", 63: "SD_DAT0", 67: "SD_DAT1", 69: "SD_DAT2", 61: "SD_DAT3",
    75: "SD_PWR_ON",
    # power outputs of the module, I/O voltage reference
    78: "+3V3", 84: "+3V3", 86: "+3V3", 88: "+1V8", 90: "+1V8",
    # camera/display I2C (BCM GPIO44 = SDA0, GPIO45 = SCL0; Linux i2c-10)
    82: "I2C0_SDA", 80: "I2C0_SCL",
    97: "CAM_GPIO", 92: "RUN_PG", 93: "nRPIBOOT", 99: "GLOBAL_EN",
    # USB 2.0 (rpiboot flashing)
    103: "USB2_N", 105: "USB2_P",
    # CSI-2 camera 1 (4 lanes wired; the HQ camera uses D0/D1)
    115: "CAM1_D0_N", 117: "CAM1_D0_P", 121: "CAM1_D1_N", 123: "CAM1_D1_P",
    127: "CAM1_C_N", 129: "CAM1_C_P", 133: "CAM1_D2_N", 135: "CAM1_D2_P",
    139: "CAM1_D3_N", 141: "CAM1_D3_P",
    # DSI display 1 (2 lanes on the 15-pin connector)
    175: "DSI1_D0_N", 177: "DSI1_D0_P", 181: "DSI1_D1_N", 183: "DSI1_D1_P",
    187: "DSI1_C_N", 189: "DSI1_C_P",
}
for _n, _name in CM4_PINS.items():
    if _name == "GND":
        CM4_NETS[_n] = "GND"
    elif _name == "+5V_IN":
        CM4_NETS[_n] = "+5V"


def cm4_pin_type(n: int) -> str:
    name = CM4_PINS[n]
    if name == "GND":
        return "power_in"
    if name == "+5V_IN":
        return "power_in"
    if n in (84, 88):  # one power output per rail (others passive: ERC forbids two drivers)
        return "power_out"
    return "passive"


# ---------------------------------------------------------------------------------------
@dataclass
class Part:
    ref: str
    lib_id: str
    value: str
    footprint: str
    pins: dict[str, str | None]
    fields: dict[str, str] = field(default_factory=dict)
    in_bom: bool = True


@dataclass
class Sheet:
    name: str
    title: str
    parts: list[Part]
    notes: list[str] = field(default_factory=list)


R0402 = "Resistor_SMD:R_0402_1005Metric"
C0402 = "Capacitor_SMD:C_0402_1005Metric"
C0603 = "Capacitor_SMD:C_0603_1608Metric"
C0805 = "Capacitor_SMD:C_0805_2012Metric"
C1206 = "Capacitor_SMD:C_1206_3216Metric"
LED0603 = "LED_SMD:LED_0603_1608Metric"
TP_FP = "TestPoint:TestPoint_Pad_D1.5mm"
JST_PH2 = "Connector_JST:JST_PH_B2B-PH-K_1x02_P2.00mm_Vertical"


def R(ref, value, a, b, fp=R0402):
    return Part(ref, "Device:R", value, fp, {"1": a, "2": b})


def C(ref, value, a, b="GND", fp=C0402):
    return Part(ref, "Device:C", value, fp, {"1": a, "2": b})


def LED(ref, value, anode, cathode):
    return Part(ref, "Device:LED", value, LED0603, {"1": cathode, "2": anode})


def TP(ref, net):
    return Part(ref, "Connector:TestPoint", net, TP_FP, {"1": net}, in_bom=False)


def conn(ref, n, value, fp, nets, mp=None):
    """Generic 1xN connector; mp: net of the mounting pins (MountingPin symbol variant)."""
    pins = {str(i + 1): net for i, net in enumerate(nets)}
    assert len(pins) == n
    if mp is not None:
        pins["MP"] = mp
        lib = f"Connector_Generic_MountingPin:Conn_01x{n:02d}_MountingPin"
    else:
        lib = f"Connector_Generic:Conn_01x{n:02d}"
    return Part(ref, lib, value, fp, pins)


def _cm4_connector(ref: str, base: int) -> Part:
    pins = {str(n - base): CM4_NETS.get(n, NC) for n in range(base + 1, base + 101)}
    which = "J1" if base == 0 else "J2"
    return Part(
        ref, f"horizon_nav:CM4_{which}", f"CM4 {which} (DF40C-100DS-0.4V)",
        "Connector_Hirose_DF40:Hirose_DF40C-100DS-0.4V_2x50_P0.4mm", pins,
        fields={"MPN": "Hirose DF40C-100DS-0.4V(51)"},
    )


def _holes() -> list[Part]:
    holes = []
    for i in range(4):  # board corners, M3
        holes.append(Part(f"H{i + 1}", "Mechanical:MountingHole_Pad", "M3",
                          "MountingHole:MountingHole_3.2mm_M3_Pad_Via", {"1": "GND"}, in_bom=False))
    for i in range(4):  # CM4 standoffs, M2.5
        holes.append(Part(f"H{i + 5}", "Mechanical:MountingHole_Pad", "M2.5 (CM4)",
                          "MountingHole:MountingHole_2.7mm_M2.5_Pad_Via", {"1": "GND"}, in_bom=False))
    return holes


# ---------------------------------------------------------------------------------------
SHEETS: list[Sheet] = [
    Sheet("cm4", "Compute Module 4 connectors", [
        _cm4_connector("J1", 0),
        _cm4_connector("J2", 100),
        C("C1", "22u", "+5V", fp=C0805), C("C2", "22u", "+5V", fp=C0805),
        C("C3", "100n", "+5V"), C("C4", "1u", "+3V3"), C("C5", "100n", "+1V8"),
        TP("TP1", "GLOBAL_EN"), TP("TP2", "RUN_PG"),
        *_holes(),
    ], notes=[
        "Both 100-pin Hirose DF40C-100DS-0.4V receptacles. Symbol pin n of J2 = CM4 pin 100+n.",
        "GPIO_VREF (78) tied to +3V3: all GPIO are 3.3 V. USB_OTG_ID (101) open: device mode for rpiboot.",
        "GLOBAL_EN/RUN_PG/EEPROM_nWP keep the module's internal pull-ups; test points only.",
    ]),
    Sheet("power", "Power: 5 V input, reverse-polarity and over-current protection, rails", [
        Part("J3", "Connector:USB_C_Receptacle_PowerOnly_6P", "USB-C 5V IN",
             "Connector_USB:USB_C_Receptacle_GCT_USB4125-xx-x_6P_TopMnt_Horizontal",
             {"A9": "VBUS_IN", "B9": "VBUS_IN", "A12": "GND", "B12": "GND", "A5": "CC1", "B5": "CC2",
              "S1": "GND"}),
        R("R1", "5.1k", "CC1", "GND"), R("R2", "5.1k", "CC2", "GND"),
        Part("D1", "Device:D_TVS", "SMAJ5.0A", "Diode_SMD:D_SMA", {"1": "VBUS_IN", "2": "GND"}),
        Part("Q1", "Transistor_FET:DMP3013SFV", "DMP3013SFV", "Package_SON:Diodes_PowerDI3333-8",
             {"1": "VIN_PROT", "2": "VIN_PROT", "3": "VIN_PROT", "4": "RP_GATE", "5": "VBUS_IN"}),
        R("R3", "10k", "RP_GATE", "GND"),
        Part("U1", "Power_Management:TPS2592xx", "TPS2592AA",
             "Package_SON:VSON-10-1EP_3x3mm_P0.5mm_EP1.65x2.4mm_ThermalVias",
             {"1": "EF_DVDT", "2": "EF_EN", "3": "VIN_PROT", "4": "VIN_PROT", "5": "VIN_PROT",
              "6": "+5V", "7": "+5V", "8": "+5V", "9": NC, "10": "EF_ILIM", "11": "GND"}),
        R("R4", "100k", "VIN_PROT", "EF_EN"),
        R("R5", "4.7k", "EF_ILIM", "GND"),
        C("C6", "22n", "EF_DVDT"),
        C("C7", "10u", "VIN_PROT", fp=C0805), C("C8", "100n", "VIN_PROT"),
        C("C9", "47u", "+5V", fp=C1206), C("C10", "47u", "+5V", fp=C1206),
        Part("U2", "Regulator_Linear:AP7361C-33E", "AP7361C-33E", "Package_TO_SOT_SMD:SOT-223-3_TabPin2",
             {"1": "+5V", "2": "GND", "3": "+3V3P"}),
        C("C11", "10u", "+5V", fp=C0805), C("C12", "10u", "+3V3P", fp=C0805),
        R("R6", "1k", "+5V", "PWR_LED_A"), LED("D2", "green PWR", "PWR_LED_A", "GND"),
        Part("#FLG01", "power:PWR_FLAG", "PWR_FLAG", "", {"1": "VIN_PROT"}, in_bom=False),
        Part("#FLG02", "power:PWR_FLAG", "PWR_FLAG", "", {"1": "GND"}, in_bom=False),
        TP("TP3", "VBUS_IN"), TP("TP4", "+5V"), TP("TP5", "+3V3"), TP("TP6", "+1V8"),
        TP("TP7", "+3V3P"), TP("TP8", "GND"), TP("TP9", "GND"),
    ], notes=[
        "USB-C sink (5.1k on CC1/CC2): 5 V up to 3 A from a 3 A source.",
        "Q1: P-MOSFET reverse-polarity protection (drain to input, gate to GND).",
        "U1 TPS2592AA eFuse: current limit set by R5 (check the datasheet ILIM equation), dV/dt by C6.",
        "U2 AP7361C 3.3 V / 1 A LDO for camera, display logic (+3V3P). CM4 +3V3 (300 mA) for IMU, SD, pull-ups.",
    ]),
    Sheet("camera", "Camera: 22-pin 0.5 mm CSI-2 connector on CAM1", [
        conn("J4", 22, "CSI CAM1 (22p 0.5mm)",
             "Connector_FFC-FPC:Hirose_FH12-22S-0.5SH_1x22-1MP_P0.50mm_Horizontal",
             ["GND", "CAM1_D0_N", "CAM1_D0_P", "GND", "CAM1_D1_N", "CAM1_D1_P", "GND",
              "CAM1_C_N", "CAM1_C_P", "GND", "CAM1_D2_N", "CAM1_D2_P", "GND", "CAM1_D3_N",
              "CAM1_D3_P", "GND", "CAM_GPIO", NC, "GND", "I2C0_SCL", "I2C0_SDA", "+3V3P"], mp="GND"),
        C("C13", "1u", "+3V3P", fp=C0603), C("C14", "100n", "+3V3P"),
        R("R7", "4.7k", "+3V3", "I2C0_SDA"), R("R8", "4.7k", "+3V3", "I2C0_SCL"),
    ], notes=[
        "Raspberry Pi HQ camera (IMX477, 2 lanes); all 4 CAM1 lanes wired for 4-lane sensors.",
        "Pin 17 (CAM_IO0, sensor power enable) <- CM4 Camera_GPIO (97); pin 18 (LED) unused.",
        "I2C0 = BCM GPIO44 (SDA0) / GPIO45 (SCL0), Linux /dev/i2c-10, shared with the display.",
    ]),
    Sheet("display", "Display: DSI1 15-pin 1 mm connector for the 7\" touch display", [
        conn("J5", 15, "DSI1 (15p 1.0mm)", "Connector_FFC-FPC:TE_1-84952-5_1x15-1MP_P1.0mm_Horizontal",
             ["GND", "DSI1_D1_N", "DSI1_D1_P", "GND", "DSI1_C_N", "DSI1_C_P", "GND", "DSI1_D0_N",
              "DSI1_D0_P", "GND", "I2C0_SCL", "I2C0_SDA", "GND", "+3V3P", "+3V3P"], mp="GND"),
        conn("J6", 2, "DISPLAY 5V", JST_PH2, ["+5V", "GND"]),
        C("C15", "100n", "+3V3P"), C("C16", "10u", "+5V", fp=C0805),
    ], notes=[
        "15-pin 1 mm DSI: the ribbon that ships with the 7\" display plugs in directly; 2 lanes.",
        "Touch (FT5406) is read by the display's bridge over I2C0 (i2c-10). Display 5 V from J6.",
    ]),
    Sheet("imu", "IMU: TDK ICM-42688-P on I2C1 + Qwiic connector", [
        Part("U3", "horizon_nav:ICM-42688-P", "ICM-42688-P", "Package_LGA:LGA-14_3x2.5mm_P0.5mm_LayoutBorder3x4y",
             {"1": "GND", "2": NC, "3": NC, "4": "IMU_INT1", "5": "+3V3", "6": "GND", "7": "GND",
              "8": "+3V3", "9": "IMU_INT2", "10": NC, "11": NC, "12": "+3V3", "13": "I2C1_SCL",
              "14": "I2C1_SDA"}),
        R("R23", "10k", "IMU_INT2", "GND"),
        C("C17", "100n", "+3V3"), C("C18", "2.2u", "+3V3", fp=C0603), C("C19", "100n", "+3V3"),
        R("R9", "2.2k", "+3V3", "I2C1_SDA"), R("R10", "2.2k", "+3V3", "I2C1_SCL"),
        conn("J7", 4, "Qwiic (I2C1)", "Connector_JST:JST_SH_SM04B-SRSS-TB_1x04-1MP_P1.00mm_Horizontal",
             ["GND", "+3V3", "I2C1_SDA", "I2C1_SCL"], mp="GND"),
    ], notes=[
        "AP_AD0 (1) to GND: I2C address 0x68. AP_CS (12) to VDDIO: I2C mode. INT2 (9) to GND via 10k (unused), RESV (7) to GND.",
        "Decoupling per datasheet: 100 nF at VDD (8) + 2.2 uF bulk, 100 nF at VDDIO (5).",
        "Qwiic/STEMMA QT (JST SH 1 mm): 1 GND, 2 3V3, 3 SDA, 4 SCL.",
    ]),
    Sheet("userio", "User I/O: button, LEDs, buzzer, GNSS connector", [
        conn("J8", 2, "LOCATE BUTTON", JST_PH2, ["BTN_SW", "GND"]),
        Part("SW1", "Switch:SW_Push", "LOCATE", "Button_Switch_SMD:SW_SPST_TL3342", {"1": "BTN_SW", "2": "GND"}),
        R("R11", "10k", "+3V3", "BTN_SW"), R("R12", "1k", "BTN_SW", "BUTTON_LOCATE"),
        C("C20", "100n", "BUTTON_LOCATE"),
        R("R13", "330", "LED_STATUS", "LED_STATUS_A"), LED("D3", "green STATUS", "LED_STATUS_A", "GND"),
        R("R14", "330", "LED_ERROR", "LED_ERROR_A"), LED("D4", "red ERROR", "LED_ERROR_A", "GND"),
        R("R15", "470", "+3V3", "LED_ACT_A"), LED("D5", "yellow ACT", "LED_ACT_A", "nLED_ACT"),
        Part("BZ1", "Device:Buzzer", "5V active buzzer", "Buzzer_Beeper:Buzzer_12x9.5RM7.6",
             {"1": "+5V", "2": "BUZZER_DRV"}),
        Part("Q2", "Transistor_FET:2N7002", "2N7002", "Package_TO_SOT_SMD:SOT-23",
             {"1": "BUZZER_G", "2": "GND", "3": "BUZZER_DRV"}),
        R("R16", "100", "BUZZER", "BUZZER_G"), R("R17", "100k", "BUZZER_G", "GND"),
        Part("D6", "Device:D", "1N4148W", "Diode_SMD:D_SOD-123", {"1": "+5V", "2": "BUZZER_DRV"}),
        conn("J9", 6, "GNSS (JST-GH 6)", "Connector_JST:JST_GH_SM06B-GHS-TB_1x06-1MP_P1.25mm_Horizontal",
             ["+5V", "GNSS_RXD", "GNSS_TXD", "GNSS_PPS", "+3V3", "GND"], mp="GND"),
        TP("TP10", "I2C1_SDA"), TP("TP11", "I2C1_SCL"), TP("TP12", "GNSS_TXD"), TP("TP13", "GNSS_RXD"),
        TP("TP14", "I2C0_SDA"), TP("TP15", "I2C0_SCL"),
    ], notes=[
        "Button: panel switch on J8 or on-board SW1 to GND; 10k pull-up, 1k + 100 nF RC (software debounces too).",
        "LEDs active high from GPIO27 (status) / GPIO23 (error); ACT is the CM4's activity output (active low).",
        "Buzzer: 5 V active buzzer switched by 2N7002 from GPIO22, 1N4148W flyback.",
        "GNSS J9: 1 +5V, 2 GNSS TX -> CM4 RXD (GPIO15), 3 CM4 TXD (GPIO14) -> GNSS RX, 4 PPS (GPIO18), 5 +3V3 (V_BCKP), 6 GND.",
    ]),
    Sheet("ethernet", "Ethernet: gigabit magjack on the CM4 PHY", [
        Part("J10", "Connector:RJ45_JK0654219", "JK0654219NL", "Connector_RJ:RJ45_Pulse_JK0654219NL_Horizontal",
             {"11": "ETH_TRD0_P", "10": "ETH_TRD0_N", "4": "ETH_TRD1_P", "5": "ETH_TRD1_N",
              "3": "ETH_TRD2_P", "2": "ETH_TRD2_N", "8": "ETH_TRD3_P", "9": "ETH_TRD3_N",
              "12": "ETH_CT", "6": "ETH_CT", "1": "ETH_CT", "7": "ETH_CT",
              "16": "ETH_LED1_A", "15": "ETH_nLED3", "14": "ETH_LED2_A", "13": "ETH_nLED1", "SH": "GND"}),
        C("C21", "100n", "ETH_CT"), C("C22", "100n", "ETH_CT"),
        R("R18", "330", "+3V3", "ETH_LED1_A"), R("R19", "330", "+3V3", "ETH_LED2_A"),
    ], notes=[
        "CM4 Ethernet_Pair0..3 go straight to the magjack (magnetics inside); centre taps to GND via 100 nF.",
        "LED1 (green, activity) <- Ethernet_nLED3; LED2 (speed) <- Ethernet_nLED1; both active low, 3.3 V.",
    ]),
    Sheet("usb_sd", "USB (rpiboot flashing), microSD", [
        Part("J11", "Connector:USB_C_Receptacle_USB2.0_16P", "USB-C FLASH",
             "Connector_USB:USB_C_Receptacle_GCT_USB4105-xx-A_16P_TopMnt_Horizontal",
             {"A4": "USB_VBUS", "A9": "USB_VBUS", "B4": "USB_VBUS", "B9": "USB_VBUS",
              "A1": "GND", "A12": "GND", "B1": "GND", "B12": "GND", "S1": "GND",
              "A5": "USB_CC1", "B5": "USB_CC2", "A6": "USB2_P", "B6": "USB2_P",
              "A7": "USB2_N", "B7": "USB2_N", "A8": NC, "B8": NC}),
        R("R20", "5.1k", "USB_CC1", "GND"), R("R21", "5.1k", "USB_CC2", "GND"),
        Part("U4", "Power_Protection:USBLC6-2SC6", "USBLC6-2SC6", "Package_TO_SOT_SMD:SOT-23-6",
             {"1": "USB2_P", "6": "USB2_P", "3": "USB2_N", "4": "USB2_N", "2": "GND", "5": "USB_VBUS"}),
        Part("#FLG03", "power:PWR_FLAG", "PWR_FLAG", "", {"1": "USB_VBUS"}, in_bom=False),
        Part("SW2", "Switch:SW_Push", "nRPIBOOT", "Button_Switch_SMD:SW_SPST_TL3342",
             {"1": "nRPIBOOT", "2": "GND"}),
        Part("J12", "Connector:Micro_SD_Card_Det2", "microSD", "Connector_Card:microSD_HC_Hirose_DM3AT-SF-PEJM5",
             {"1": "SD_DAT2", "2": "SD_DAT3", "3": "SD_CMD", "4": "SD_VDD", "5": "SD_CLK", "6": "GND",
              "7": "SD_DAT0", "8": "SD_DAT1", "9": NC, "10": NC, "11": "GND"}),
        Part("U5", "Power_Management:TPS22917DBV", "TPS22917DBV", "Package_TO_SOT_SMD:SOT-23-6",
             {"1": "+3V3", "2": "GND", "3": "SD_PWR_ON", "4": NC, "5": "SD_QOD", "6": "SD_VDD"}),
        R("R22", "100", "SD_QOD", "SD_VDD"),
        C("C23", "1u", "+3V3", fp=C0603), C("C24", "4.7u", "SD_VDD", fp=C0603), C("C25", "100n", "SD_VDD"),
    ], notes=[
        "USB-C device port on CM4 USB2 (D+/D-) for rpiboot; VBUS is not connected to the 5 V rail.",
        "Hold SW2 (nRPIBOOT to GND) at power-up to boot the CM4 as a USB mass-storage device.",
        "microSD card power switched by U5 from SD_PWR_ON (CM4 Lite boots from the card).",
    ]),
]


def all_parts() -> list[tuple[Sheet, Part]]:
    return [(s, p) for s in SHEETS for p in s.parts]
