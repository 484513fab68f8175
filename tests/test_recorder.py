"""gcs.flight.recorder: the run folder written as the flight goes, and what it hands to metrics."""

import numpy as np

from gcs.flight.recorder import SERIES_BATCH, Recorder
from gcs.flight.snapshot import FormationSample, TickSample, frozen
from gcs.mission import frames
from gcs.sim.result import SimResult


def test_the_series_is_written_in_batches_and_every_tick_is_there_after_close(paper_mission, tmp_path):
    rec = Recorder(tmp_path, paper_mission, 50.0)
    rec.open()
    rec.open_series()
    rng = np.random.default_rng(3)
    n, ticks = len(paper_mission.vehicles), 2 * SERIES_BATCH + 3
    pos = rng.uniform(-50, 250, (ticks, n, 3))
    for k in range(ticks):
        rec.take(TickSample(0.02 * k, "formation", frozen(pos[k]), frozen(rng.normal(size=(n, 2))),
                            frozen(rng.normal(size=(n, 3))), frozen(rng.normal(size=(n, 2)))))
        if k == SERIES_BATCH - 2:                            # before a batch is full nothing is on disk yet
            assert len((tmp_path / "timeseries.csv").read_text().splitlines()) == 1
    rec.close()
    ts = np.genfromtxt(tmp_path / "timeseries.csv", delimiter=",", names=True, dtype=None, encoding=None)
    assert len(ts) == ticks and (ts["phase"] == "formation").all()
    for i, v in enumerate(paper_mission.vehicles):
        lat, lon, _ = frames.ned_to_geodetic(paper_mission.geodetic_origin, pos[:, i])   # one by one, as before
        assert np.allclose(ts[f"{v.id}_lat_deg"], lat, atol=2e-8) and np.allclose(ts[f"{v.id}_lon_deg"], lon, atol=2e-8)
        assert np.allclose(ts[f"{v.id}_n_m"], pos[:, i, 0], atol=1e-4)


def test_a_reused_folder_keeps_its_event_log_marked(paper_mission, tmp_path):
    (tmp_path / "events.log").write_text("    1.000 s  an earlier run\n")
    rec = Recorder(tmp_path, paper_mission, 50.0)
    rec.open()
    rec.event(2.5, "connected")
    rec.close()
    lines = (tmp_path / "events.log").read_text().splitlines()
    assert lines[0].endswith("an earlier run") and "a new run" in lines[1] and lines[2].endswith("connected")


def test_the_flight_record_is_the_same_result_type_as_sim(paper_mission, tmp_path):
    rec = Recorder(tmp_path, paper_mission, 50.0)
    n = len(paper_mission.vehicles)
    for k in range(30):                                      # 1.5 m/s^2 along north for every vehicle
        t = 0.02 * k
        vel = np.column_stack([np.full(n, 1.5 * t), np.zeros(n)])
        f = FormationSample(t, frozen(vel), frozen(np.zeros(n)), frozen(np.zeros((1, 2))), frozen(np.zeros(n)), k == 29)
        rec.take(TickSample(10.0 + t, "formation", frozen(np.zeros((n, 3))), frozen(vel), frozen(np.zeros((n, 3))),
                            frozen(np.zeros((n, 2))), formation=f))
    rec.record.events = [(9.0, "before the formation"), (10.2, "in it"), (99.0, "after the series")]
    r = rec.record.result(t0_s=10.0)
    assert isinstance(r, SimResult) and r.method == "flight" and r.seed is None
    assert r.pos_m.shape == (30, n, 2) and r.t_s[-1] == 0.58
    assert [e for _, e in r.events] == ["in it"] and np.isclose(r.events[0][0], 0.2)
    assert r.arrived_s == 0.58                                            # the tick that said so
    assert np.allclose(r.max_accel_m_s2, 1.5, atol=0.05)                  # differenced over >= 0.1 s
