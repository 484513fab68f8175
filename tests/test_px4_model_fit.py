"""The stub's vehicle model against PX4 itself: the commands of a measured PX4 1.16 SITL
velocity-step trace (tests/data/README.md) replayed through px4wire.physics.step."""

from pathlib import Path

import numpy as np

from px4wire.physics import Command, State, VehicleParams, step

TRACE = Path(__file__).parent / "data" / "px4_velocity_steps.csv"
DT_S = 0.01                                    # the stub's physics step (sitl_stub.server.StubConfig.physics_hz)


def _trace():
    d = np.genfromtxt(TRACE, delimiter=",", names=True)
    return d["t_s"], np.column_stack([d["cmd_vn"], d["cmd_ve"]]), np.column_stack([d["vn"], d["ve"]])


def replay(p: VehicleParams):
    """(T, 2) model velocity at the trace's sample times, fed the trace's commands."""
    t, cmd, meas = _trace()
    s = State(np.array([[0.0, 0.0, -6.5]]), np.array([[meas[0, 0], meas[0, 1], 0.0]]))
    out, now = np.zeros_like(meas), t[0]
    for j in range(len(t)):
        while now < t[j]:
            k = max(0, np.searchsorted(t, now, "right") - 1)
            s = step(s, Command.velocity(np.array([[cmd[k, 0], cmd[k, 1], 0.0]])), DT_S, p)
            now += DT_S
        out[j] = s.vel_ned_m_s[0, :2]
    return out


def rise_times_s(v: np.ndarray) -> np.ndarray:
    """Per command step: seconds until 63 % of the change along the step's direction."""
    t, cmd, _ = _trace()
    ch = list(np.flatnonzero(np.any(np.abs(np.diff(cmd, axis=0)) > 1e-6, axis=1)) + 1) + [len(t)]
    out = []
    for a, b in zip(ch[:-1], ch[1:], strict=True):
        dv = cmd[a] - cmd[a - 1]
        prog = (v[a:b] - cmd[a - 1]) @ dv / (dv @ dv)
        hit = np.flatnonzero(prog >= 0.632)
        out.append(t[a + hit[0]] - t[a] if len(hit) else np.inf)
    return np.array(out)


def test_px4_model_follows_the_measured_px4_response():
    """The issue's bar: velocity RMS difference over the whole trace <= 0.3 m/s, and every
    step's 63 % time within 25 % of PX4's (7 steps: up, down, 0->10, reversal, stop, diagonal)."""
    _, _, meas = _trace()
    model = replay(VehicleParams())
    rms = float(np.sqrt(np.mean(np.sum((model - meas) ** 2, axis=1))))
    assert rms <= 0.3, rms
    want, got = rise_times_s(meas), rise_times_s(model)
    assert len(want) == 7 and np.isfinite(want).all()
    np.testing.assert_array_less(np.abs(got / want - 1.0), 0.25)


def test_the_first_order_model_does_not_pass_the_same_bar():
    """The check can fail: the old first-order stub (tau 0.8 s, a_max 5) misses PX4's
    fast start and slow creep."""
    _, _, meas = _trace()
    model = replay(VehicleParams.paper(tau_s=0.8))
    rms = float(np.sqrt(np.mean(np.sum((model - meas) ** 2, axis=1))))
    ratio = rise_times_s(model) / rise_times_s(meas)
    assert rms > 0.3 or np.any(np.abs(ratio - 1.0) > 0.25)
