"""The PX4 parameters the stub uses, with PX4's names, types and defaults.

PX4 sends integer parameters "bytewise": the int32's four bytes carried in PARAM_VALUE's
float field (docs/px4-behaviour.md), so encode/decode reinterpret rather than convert.
"""

from __future__ import annotations

import struct

from pymavlink.dialects.v20 import common as mav

INT32, REAL32 = mav.MAV_PARAM_TYPE_INT32, mav.MAV_PARAM_TYPE_REAL32

# name: (type, default)
DEFAULTS: dict[str, tuple[int, float]] = {
    "COM_OF_LOSS_T": (REAL32, 1.0),      # offboard loss timeout, s
    "COM_OBL_RC_ACT": (INT32, 0),
    # offboard loss action: 0 position, 1 altitude, 2 manual, 3 RTL, 4 land, 5 hold, 6 terminate, 7 disarm
    "COM_DISARM_PRFLT": (REAL32, 10.0),  # auto-disarm if armed on the ground without take-off, s (after the spool-up)
    "COM_SPOOLUP_TIME": (REAL32, 1.0),   # motor spool-up after arming, s; the pre-flight disarm counts from its end
    "COM_DISARM_LAND": (REAL32, 2.0),    # auto-disarm after landing, s
    "MIS_TAKEOFF_ALT": (REAL32, 2.5),    # take-off altitude when none is given, m
    "MPC_LAND_SPEED": (REAL32, 0.7),     # landing descent rate, m/s
    "MPC_XY_VEL_MAX": (REAL32, 12.0),    # horizontal speed limit, m/s
    "MPC_ACC_HOR": (REAL32, 3.0),        # horizontal acceleration in position modes, m/s^2 (not offboard velocity)
    "MPC_Z_VEL_MAX_UP": (REAL32, 3.0),
    "MPC_Z_VEL_MAX_DN": (REAL32, 1.5),
    "MPC_XY_VEL_P_ACC": (REAL32, 1.8),   # velocity loop (PositionControl): P, 1/s
    "MPC_XY_VEL_I_ACC": (REAL32, 0.4),   # I, 1/s^2
    "MPC_XY_VEL_D_ACC": (REAL32, 0.2),   # D
    "MPC_Z_VEL_P_ACC": (REAL32, 4.0),
    "MPC_Z_VEL_I_ACC": (REAL32, 2.0),
    "MPC_TILTMAX_AIR": (REAL32, 45.0),   # tilt limit, deg: horizontal acceleration <= g tan(tilt)
    "SIH_KDV": (REAL32, 1.0),            # SIH linear drag, N/(m/s)
    "SIH_MASS": (REAL32, 1.0),           # SIH mass, kg
    "RTL_RETURN_ALT": (REAL32, 60.0),    # m above home
    "MAV_SYS_ID": (INT32, 1),
}

# parameters that set the vehicle model (px4wire.physics.VehicleParams field, per vehicle)
MODEL_FIELDS = {"MPC_XY_VEL_MAX": "v_max_m_s", "MPC_Z_VEL_MAX_UP": "v_up_max_m_s",
                "MPC_Z_VEL_MAX_DN": "v_down_max_m_s", "MPC_XY_VEL_P_ACC": "vel_p_acc_1_s",
                "MPC_XY_VEL_I_ACC": "vel_i_acc_1_s2", "MPC_XY_VEL_D_ACC": "vel_d_acc",
                "MPC_Z_VEL_P_ACC": "z_vel_p_acc_1_s", "MPC_Z_VEL_I_ACC": "z_vel_i_acc_1_s2",
                "MPC_TILTMAX_AIR": "tilt_max_deg"}


# effective model gain per PX4 parameter unit, fitted to PX4 1.16 SITL's measured velocity
# steps (tests/data/px4_velocity_steps.csv, tests/test_px4_model_fit.py): the SIH airframe
# is not the ideal plant the PID's gains assume (attitude loop, hover-thrust estimate), so
# the model's gains are PX4's parameters times these factors; 1 where not fitted
FIT_SCALE = {"MPC_XY_VEL_P_ACC": 2.005 / 1.8, "MPC_XY_VEL_I_ACC": 0.37 / 0.4, "MPC_XY_VEL_D_ACC": 0.201 / 0.2,
             "MPC_TILTMAX_AIR": 41.1 / 45.0}


def model_values(table: ParamTable) -> dict[str, float]:
    """The VehicleParams fields one vehicle's parameters give (drag from SIH_KDV / SIH_MASS)."""
    out = {f: table[n] * FIT_SCALE.get(n, 1.0) for n, f in MODEL_FIELDS.items()}
    out["drag_1_s"] = table["SIH_KDV"] / max(table["SIH_MASS"], 1e-6)
    return out


def encode(ptype: int, value: float) -> float:
    """The float that carries `value` in PARAM_VALUE.param_value."""
    if ptype == INT32:
        return struct.unpack("<f", struct.pack("<i", int(value)))[0]
    return float(value)


def decode(ptype: int, carried: float) -> float:
    """Inverse of encode: the parameter's value from PARAM_SET/PARAM_VALUE's float."""
    if ptype == INT32:
        return float(struct.unpack("<i", struct.pack("<f", carried))[0])
    return float(carried)


class ParamTable:
    """One vehicle's parameters, in PX4's index order (sorted by name)."""

    def __init__(self, overrides: dict[str, float] | None = None):
        self.names = sorted(DEFAULTS)
        self.types = {n: DEFAULTS[n][0] for n in self.names}
        self.values = {n: float(DEFAULTS[n][1]) for n in self.names}
        for k, v in (overrides or {}).items():
            self.values[k] = float(v)

    def __getitem__(self, name: str) -> float:
        return self.values[name]

    def set(self, name: str, carried: float, ptype: int) -> bool:
        """Apply a PARAM_SET; False for an unknown name (PX4 ignores those)."""
        if name not in self.values:
            return False
        self.values[name] = decode(self.types[name], carried)
        return True

    def message(self, name: str) -> mav.MAVLink_param_value_message:
        t = self.types[name]
        return mav.MAVLink_param_value_message(name.encode(), encode(t, self.values[name]), t,
                                               len(self.names), self.names.index(name))
