#!/usr/bin/env python3
"""Writes moca_base.dbc: every frame on MOCA's base CAN bus (CiA 301/402, product PDO mapping).

The DBC is the checked-in artefact; this script only keeps its 28 per-node messages consistent.
Run: python3 protocol/dbc/gen_dbc.py > protocol/dbc/moca_base.dbc
"""
NODES = [1, 2, 3, 4]
RX = ",".join(f"DRIVE{n}" for n in NODES)

out = []
w = out.append
w('VERSION "moca-base-1"\n')
w("NS_ :\n\tCM_\n\tVAL_\n\tBA_DEF_\n\tBA_\n")
w("BS_:\n")
w("BU_: MASTER " + " ".join(f"DRIVE{n}" for n in NODES) + "\n")

def msg(id_, name, dlc, tx):
    w(f"BO_ {id_} {name}: {dlc} {tx}")

def sig(name, start, length, signed, unit, rx, lo=None, hi=None):
    s = "-" if signed else "+"
    if lo is None:
        lo, hi = (-(2 ** (length - 1)), 2 ** (length - 1) - 1) if signed else (0, 2 ** length - 1)
    w(f' SG_ {name} : {start}|{length}@1{s} (1,0) [{lo}|{hi}] "{unit}" {rx}')

msg(0, "NMT", 2, "MASTER")
sig("NMT_Command", 0, 8, False, "", RX)
sig("NMT_Node", 8, 8, False, "", RX, 0, 127)
w("")
msg(0x80, "SYNC", 0, "MASTER")
w("")
for n in NODES:
    d = f"DRIVE{n}"
    msg(0x80 + n, f"EMCY_{n}", 8, d)
    sig("ErrorCode", 0, 16, False, "", "MASTER")
    sig("ErrorRegister", 16, 8, False, "", "MASTER")
    sig("VendorData", 24, 40, False, "", "MASTER")
    w("")
    msg(0x180 + n, f"TPDO1_{n}", 6, d)
    sig("Statusword", 0, 16, False, "", "MASTER")
    sig("VelocityActualValue", 16, 32, True, "counts/s", "MASTER")
    w("")
    msg(0x200 + n, f"RPDO1_{n}", 6, "MASTER")
    sig("Controlword", 0, 16, False, "", d)
    sig("TargetVelocity", 16, 32, True, "counts/s", d)
    w("")
    msg(0x280 + n, f"TPDO2_{n}", 4, d)
    sig("PositionActualValue", 0, 32, True, "counts", "MASTER")
    w("")
    msg(0x580 + n, f"SDO_TX_{n}", 8, d)
    sig("SDO_Command", 0, 8, False, "", "MASTER")
    sig("SDO_Index", 8, 16, False, "", "MASTER")
    sig("SDO_SubIndex", 24, 8, False, "", "MASTER")
    sig("SDO_Data", 32, 32, False, "", "MASTER")
    w("")
    msg(0x600 + n, f"SDO_RX_{n}", 8, "MASTER")
    sig("SDO_Command", 0, 8, False, "", d)
    sig("SDO_Index", 8, 16, False, "", d)
    sig("SDO_SubIndex", 24, 8, False, "", d)
    sig("SDO_Data", 32, 32, False, "", d)
    w("")
    msg(0x700 + n, f"Heartbeat_{n}", 1, d)
    sig("NMT_State", 0, 8, False, "", "MASTER")
    w("")

# The master's own heartbeat (node-id 127 by default, watchdog.master_heartbeat_ms), which every
# drive's consumer 0x1016:01 watches.
msg(0x77F, "Heartbeat_Master", 1, "MASTER")
sig("NMT_State", 0, 8, False, "", ",".join(f"DRIVE{n}" for n in NODES))
w("")

w('CM_ "MOCA base bus: four CiA 402 velocity drives (node-ids 1-4) and the bridge (CANopen master). '
  'RPDO1 synchronous (0x1400 transmission type 1: acted on at the SYNC after reception); TPDO1 and TPDO2 sent on every SYNC (type 1). '
  'Start-up SDOs (expedited, on SDO_RX/SDO_TX): see the README\'s bus section. '
  'Little-endian throughout. Source of truth for the bytes: protocol::can (Rust).";')
w('CM_ BO_ 0 "NMT node control: command, node-id (0 = all nodes).";')
w('CM_ BO_ 128 "SYNC: the base cycle; drives answer with TPDO1 and TPDO2.";')
for n in NODES:
    w(f'CM_ SG_ {0x180 + n} Statusword "CiA 402 0x6041; state = value & 0x6F (or 0x4F); bit 3 fault, bit 4 voltage enabled '
      f'(clear: no motor power, e.g. the e-stop), bit 7 warning, bit 9 remote (MOCA_STATUS drive_statusword carries the word).";')
    w(f'CM_ SG_ {0x200 + n} Controlword "CiA 402 0x6040: 0x06 shutdown, 0x07 switch on, 0x0F enable operation, 0x00 disable voltage, 0x02 quick stop, rising edge of 0x80 fault reset.";')
    w(f'CM_ SG_ {0x580 + n} SDO_Data "Expedited data (little-endian, 4-n bytes valid) or SDO abort code.";')
# EMCY (issue 15): the classification is protocol::can::emcy::EmcySeverity's.
for n in NODES:
    w(f'CM_ SG_ {0x80 + n} ErrorCode "CiA 301 EMCY error code (0x1003 keeps the history, newest first). The master '
      '(protocol::can::emcy::EmcySeverity) makes a warning, counted and logged with no stop, of 0x8110, 0x8120, 0x8140 '
      'and of any code whose error register has only the generic and communication bits; anything else is a fault '
      '(quick stop, the history read).";')
    w(f'CM_ SG_ {0x80 + n} ErrorRegister "CiA 301 0x1001: bit 0 generic, 1 current, 2 voltage, 3 temperature, '
      '4 communication, 5 device profile, 7 manufacturer.";')
w("")
w('VAL_ 0 NMT_Command 1 "start" 2 "stop" 128 "enter_pre_operational" 129 "reset_node" 130 "reset_communication" ;')
for n in NODES:
    w(f'VAL_ {0x700 + n} NMT_State 0 "boot_up" 4 "stopped" 5 "operational" 127 "pre_operational" ;')
# The EMCY codes protocol::can::emcy::code names (CiA 301 / 402).
EMCY_CODES = [
    (0x0000, "error_reset_or_no_error"), (0x1000, "generic"), (0x2310, "continuous_over_current"),
    (0x2320, "short_circuit"), (0x3110, "mains_over_voltage"), (0x3210, "dc_link_over_voltage"),
    (0x3220, "dc_link_under_voltage"), (0x4210, "device_temperature"), (0x4310, "drive_temperature"),
    (0x4410, "motor_temperature"), (0x5000, "device_hardware"), (0x6000, "device_software"),
    (0x6010, "watchdog_reset"), (0x7121, "motor_blocked"), (0x7300, "sensor"), (0x7305, "encoder"),
    (0x8110, "can_overrun"), (0x8120, "can_error_passive"), (0x8130, "heartbeat_or_life_guard_error"),
    (0x8140, "can_bus_off_recovered"), (0x8210, "pdo_length_error"), (0x8220, "pdo_length_exceeded"),
    (0x8400, "velocity_controller"), (0x8611, "following_error"), (0x9000, "external"),
]
for n in NODES:
    w(f"VAL_ {0x80 + n} ErrorCode " + " ".join(f'{c} "{t}"' for c, t in EMCY_CODES) + " ;")
print("\n".join(out))
