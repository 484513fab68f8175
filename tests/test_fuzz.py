"""Bad input, generated: invalid mission files (hypothesis) and random or mutated MAVLink
frames at the ground station's parser. (The stub's parser: tests/test_stub_px4.py.)"""

import asyncio
import copy
import json
import random

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mav

from gcs import cli, mission
from gcs.errors import MissionError
from gcs.link.urls import Endpoint
from gcs.link.vehicle import VehicleLink
from tests.conftest import PAPER
from tests.stubkit import ORIGIN, fuzzed_frames

DOC = json.loads(PAPER.read_text())


def _paths(node, path=()):
    """Every (path, value) in a JSON document; path elements are keys or list indices."""
    yield path, node
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _paths(v, path + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _paths(v, path + (i,))


PATHS = [p for p, _ in _paths(DOC) if p and p[0] != "description"]
WRONG = st.one_of(st.none(), st.booleans(), st.text(max_size=5), st.lists(st.integers(), max_size=3),
                  st.dictionaries(st.text(max_size=3), st.integers(), max_size=2),
                  st.sampled_from([-1, 0, -1e9, 1e12, 0.5, 3]))


@st.composite
def broken_missions(draw):
    """(document, what was done, the path mutated): a paper mission with one thing wrong."""
    doc = copy.deepcopy(DOC)
    path = draw(st.sampled_from(PATHS))
    parent = doc
    for k in path[:-1]:
        parent = parent[k]
    key = path[-1]
    kind = draw(st.sampled_from(["wrong", "delete", "unknown"]))
    if kind == "wrong":
        parent[key] = draw(WRONG)
    elif kind == "delete" and isinstance(parent, dict):
        del parent[key]
    elif isinstance(parent, dict):
        parent["x_" + str(key)] = 1
    else:
        parent.append(draw(WRONG))
    return doc, kind, path


def _name(path) -> str:
    out = ""
    for k in path:
        out += f"[{k}]" if isinstance(k, int) else (f".{k}" if out else k)
    return out


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(broken_missions())
def test_every_broken_mission_is_one_line_naming_the_field(case):
    doc, kind, path = case
    try:
        mission.parse(doc)
    except MissionError as e:
        msg = str(e)
        assert "\n" not in msg and msg, msg
        where = msg.split(":", 1)[0]
        # the error's JSON path is the mutated field, one of its parents or children, or
        # (a cross-field check) a field that names it in the text
        top = path[0]
        assert where.split(".")[0].split("[")[0] == top or top in msg or _name(path[:1]) in msg, (kind, path, msg)
        return
    # accepted: only if the change left a valid mission (an optional key removed, or a
    # value that happens to be allowed)
    assert kind in ("delete", "wrong"), (kind, path)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                  HealthCheck.function_scoped_fixture])
@given(case=broken_missions())
def test_gcs_fly_on_a_broken_mission_exits_2_with_one_line_before_any_link(case, tmp_path, capsys, monkeypatch):
    doc, _, _ = case
    try:
        mission.parse(doc)
        return                                        # a valid variant: not this test's business
    except MissionError:
        pass
    import gcs.flight.fly

    monkeypatch.setattr(gcs.flight.fly.Flight, "run", lambda self: pytest.fail("a flight was started"))
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(doc))
    assert cli.main(["fly", str(path), "--quiet", "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"gcs: error: {path}: "), err


@pytest.mark.parametrize("text", ["", "{", "[1, 2]", "null", '{"name": 1}', "\xff\xfe", "{" * 5000])
def test_not_a_mission_at_all(tmp_path, capsys, text):
    path = tmp_path / "bad.json"
    path.write_bytes(text.encode("utf-8", "surrogateescape") if text != "\xff\xfe" else b"\xff\xfe{")
    assert cli.main(["plan", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("gcs: error:"), err


def _frames(rng: random.Random, n: int) -> list[bytes]:
    """Fuzzed datagrams (tests.stubkit.fuzzed_frames) made from what a vehicle sends."""
    enc = mav.MAVLink(None, 1, 1)
    good = [m.pack(enc) for m in (
        mav.MAVLink_heartbeat_message(2, 12, 157, 393216, 4, 3),
        mav.MAVLink_global_position_int_message(1, 473977420, 85455940, 500000, 10000, 1, 2, 3, 0),
        mav.MAVLink_command_ack_message(400, 0),
        mav.MAVLink_statustext_message(6, b"x" * 50, 7, 0),
        mav.MAVLink_param_value_message(b"COM_OF_LOSS_T", 1.0, 9, 100, 3))]
    return fuzzed_frames(rng, good, n)


@pytest.mark.parametrize("stream", [False, True])
def test_the_ground_station_parser_survives_garbage_and_keeps_listening(stream):
    async def go():
        link = VehicleLink("UAV1", Endpoint("udpin", "127.0.0.1", 0), ORIGIN, None, expect_sysid=1)
        hb = mav.MAVLink_heartbeat_message(2, 12, 157, 393216, 4, 3).pack(mav.MAVLink(None, 1, 1))
        for data in _frames(random.Random(7 + stream), 3000):
            link._on_bytes(data, stream=stream)
        link._on_bytes(hb, stream=stream)
        link._on_bytes(hb, stream=stream)
        assert link.state.sysid == 1 and link.state.heartbeat_rx_s > 0
        assert link.rx_bad > 0 or stream
    asyncio.run(go())


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=600))
def test_any_datagram_is_safe_for_the_ground_station(data):
    async def go():
        link = VehicleLink("UAV1", Endpoint("udpin", "127.0.0.1", 0), ORIGIN, None)
        link._on_bytes(data)
        link._on_bytes(data, stream=True)
    asyncio.run(go())


def test_garbage_on_one_link_leaves_the_others_flying():
    """Over UDP: a flood of fuzzed datagrams at UAV1's port while UAV2 gets telemetry; UAV2
    hears every frame, and UAV1 still locks on to its vehicle afterwards."""
    import socket

    async def go():
        a = VehicleLink("UAV1", Endpoint("udpin", "127.0.0.1", 0), ORIGIN, None, expect_sysid=1)
        b = VehicleLink("UAV2", Endpoint("udpin", "127.0.0.1", 0), ORIGIN, None, expect_sysid=2)
        await a.open()
        await b.open()
        enc1, enc2 = mav.MAVLink(None, 1, 1), mav.MAVLink(None, 2, 1)
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        frames = _frames(random.Random(99), 2000)
        for k, data in enumerate(frames):
            sock.sendto(data, ("127.0.0.1", a.local_port))
            if k % 20 == 0:
                sock.sendto(mav.MAVLink_heartbeat_message(2, 12, 157, 393216, 4, 3).pack(enc2),
                            ("127.0.0.1", b.local_port))
                await asyncio.sleep(0)
        await asyncio.sleep(0.2)
        assert b.state.sysid == 2 and b.rx_bad == 0
        sock.sendto(mav.MAVLink_heartbeat_message(2, 12, 157, 393216, 4, 3).pack(enc1), ("127.0.0.1", a.local_port))
        await a.wait_heartbeat(2.0)
        assert a.rx_bad > 0
        sock.close()
        a.close()
        b.close()
    asyncio.run(go())
