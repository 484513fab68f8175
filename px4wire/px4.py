"""PX4's conventions on the wire (docs/px4-behaviour.md), shared by the ground station and the
stub: custom_mode layout, mode names, and the offboard setpoint type masks."""

from __future__ import annotations

# main modes (custom_mode bits 16-23)
MANUAL, ALTCTL, POSCTL, AUTO, ACRO, OFFBOARD, STABILIZED = 1, 2, 3, 4, 5, 6, 7
# AUTO sub modes (custom_mode bits 24-31)
AUTO_READY, AUTO_TAKEOFF, AUTO_LOITER, AUTO_MISSION, AUTO_RTL, AUTO_LAND = 1, 2, 3, 4, 5, 6

_MAIN_NAMES = {MANUAL: "MANUAL", ALTCTL: "ALTCTL", POSCTL: "POSCTL", AUTO: "AUTO", ACRO: "ACRO",
               OFFBOARD: "OFFBOARD", STABILIZED: "STABILIZED"}
_AUTO_NAMES = {AUTO_READY: "READY", AUTO_TAKEOFF: "TAKEOFF", AUTO_LOITER: "LOITER", AUTO_MISSION: "MISSION",
               AUTO_RTL: "RTL", AUTO_LAND: "LAND"}

# velocity only: ignore position, acceleration, yaw and yaw rate (0x0DC7)
TYPE_MASK_VELOCITY = 0x0DC7
# position only (0x0DF8): ignore velocity, acceleration, yaw and yaw rate
TYPE_MASK_POSITION = 0x0DF8

# COM_OBL_RC_ACT values
OBL_POSITION, OBL_ALTITUDE, OBL_MANUAL, OBL_RTL, OBL_LAND, OBL_HOLD, OBL_TERMINATE, OBL_DISARM = range(8)


def custom_mode(main: int, sub: int = 0) -> int:
    """PX4 custom_mode: main mode in bits 16-23, sub mode in bits 24-31."""
    return (main << 16) | (sub << 24)


def decode_mode(custom: int) -> tuple[int, int]:
    """(main, sub) from a HEARTBEAT's custom_mode."""
    return (custom >> 16) & 0xFF, (custom >> 24) & 0xFF


def mode_name(custom: int) -> str:
    """Human name, e.g. 'OFFBOARD', 'AUTO.LOITER', or 'UNKNOWN(0x...)'."""
    main, sub = decode_mode(custom)
    if main == AUTO:
        return f"AUTO.{_AUTO_NAMES.get(sub, sub)}"
    return _MAIN_NAMES.get(main, f"UNKNOWN(0x{custom:08x})")


OFFBOARD_MODE = custom_mode(OFFBOARD)
HOLD_MODE = custom_mode(AUTO, AUTO_LOITER)
LAND_MODE = custom_mode(AUTO, AUTO_LAND)
RTL_MODE = custom_mode(AUTO, AUTO_RTL)
TAKEOFF_MODE = custom_mode(AUTO, AUTO_TAKEOFF)
