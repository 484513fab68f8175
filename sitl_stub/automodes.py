"""The stub's timed auto-mode logic, run every physics step (docs/px4-behaviour.md): the
setpoints of brake-to-hold, TAKEOFF, RTL and LAND (and the failsafe descent), and the land
detector with commander's auto-disarms. AutoModes acts on its vehicle only through
sitl_stub.interface.AutoFlown."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from pymavlink.dialects.v20 import common as mav

from px4wire import px4

if TYPE_CHECKING:
    from sitl_stub.interface import AutoFlown


class AutoModes:
    """A vehicle's auto modes and land detector, run every physics step."""

    def __init__(self, v: AutoFlown):
        self.v = v

    def setpoints(self, z: float, armed: bool) -> None:
        """The auto modes' setpoints: brake, take-off, RTL, land (and a descent in a failsafe)."""
        v = self.v
        main, sub = px4.decode_mode(v.mode)
        if v.brake is not None:
            if armed and v.in_air and (v.mode == px4.HOLD_MODE or main in (px4.POSCTL, px4.ALTCTL)):
                v.brake_step()
            else:
                v.brake = None
        if v.mode == px4.TAKEOFF_MODE and armed:
            v.landed_state = mav.MAV_LANDED_STATE_TAKEOFF if z > -v.takeoff_alt_m + 0.3 else v.landed_state
            v.world.pos_sp[v.i, 2] = -v.takeoff_alt_m
            if abs(z + v.takeoff_alt_m) < 0.2:
                v.landed_state = mav.MAV_LANDED_STATE_IN_AIR
                v.set_mode(px4.HOLD_MODE)
                v.world.pos_sp[v.i, 2] = -v.takeoff_alt_m     # hold the take-off altitude
        descending = v.mode == px4.LAND_MODE or main in (px4.POSCTL, px4.ALTCTL) and v.failsafe
        if v.mode == px4.RTL_MODE and armed and v.in_air:
            rtl_z = -max(-z, v.params["RTL_RETURN_ALT"])
            horiz = np.hypot(*v.pos[:2])
            if horiz > 1.0:
                # climb (or descend) to the return altitude where it is, then fly home
                v.world.pos_sp[v.i] = (0.0, 0.0, rtl_z) if abs(z - rtl_z) < 1.0 else (v.pos[0], v.pos[1], rtl_z)
            else:
                descending = True
        if descending and armed and v.in_air:
            v.world.pos_sp[v.i, 2] = np.nan
            v.world.vel_sp[v.i] = (0.0, 0.0, v.params["MPC_LAND_SPEED"])
            v.landed_state = mav.MAV_LANDED_STATE_LANDING


    def land_detector(self, now: float, z: float, vz: float, armed: bool) -> None:
        """Landing detection and the auto-disarms (commander's handleAutoDisarm)."""
        v = self.v
        on_ground = v.landed_state == mav.MAV_LANDED_STATE_ON_GROUND
        if armed and v.took_off and z >= -0.05 and abs(vz) < 0.2 and not on_ground:
            v.landed_state = mav.MAV_LANDED_STATE_ON_GROUND
            v.touchdown_time = now
            v.world.pos_sp[v.i] = (v.pos[0], v.pos[1], 0.0)
            v.world.vel_sp[v.i] = 0.0
            v.statustext(mav.MAV_SEVERITY_INFO, "Landing detected")
        if armed and v.landed_state == mav.MAV_LANDED_STATE_ON_GROUND:
            down_s = None if v.touchdown_time is None else now - v.touchdown_time
            if v.took_off and down_s is not None and down_s >= v.params["COM_DISARM_LAND"]:
                v.disarm("Disarmed by landing")
            # the pre-flight hysteresis is COM_SPOOLUP_TIME + COM_DISARM_PRFLT
            elif (not v.took_off and v.params["COM_DISARM_PRFLT"] > 0
                  and now - v.arm_time >= v.params["COM_SPOOLUP_TIME"] + v.params["COM_DISARM_PRFLT"]):
                v.disarm("Disarmed by auto preflight disarming")
        if not v.armed and v.took_off and v.landed_state == mav.MAV_LANDED_STATE_ON_GROUND:
            v.took_off = False
