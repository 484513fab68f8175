"""Opening a flight's links: one VehicleLink per vehicle (several vehicles on one URL share
its transport), the forwarders to other ground stations, and the bundled stub for vehicles
whose connection is "stub" (started after our sockets are bound, told where to send)."""

from __future__ import annotations

from dataclasses import dataclass, field

from gcs.errors import GcsError
from gcs.flight.stubproc import StubProcess
from gcs.link.forward import Forwarder
from gcs.link.tlog import TlogWriter
from gcs.link.urls import Endpoint, parse
from gcs.link.vehicle import VehicleLink
from gcs.mission import Mission


@dataclass
class FlightLinks:
    links: list[VehicleLink]
    forwarders: list[Forwarder] = field(default_factory=list)
    stub: StubProcess | None = None
    signed: bool = False

    def close(self) -> None:
        for link in self.links:
            link.close()
        for fw in self.forwarders:
            fw.close()
        if self.stub is not None:
            self.stub.stop()


def signing_key(mission: Mission) -> bytes | None:
    """The mission's MAVLink 2 signing key (flight.signing_key_file), or None: unsigned."""
    if mission.flight.signing_key_file is None:
        return None
    from px4wire import signing
    from px4wire.errors import WireError

    try:
        return signing.load_key(mission.flight.signing_key_file)
    except WireError as e:
        raise GcsError(str(e)) from None


async def open_links(mission: Mission, speed_factor: float, tlog: TlogWriter | None, forward_urls: list[str],
                     stub_args: list[str]) -> FlightLinks:
    """Every vehicle's link open (and the stub started if any vehicle flies on it); nothing
    waited for yet. Stub vehicles: our sockets are bound first (ephemeral loopback ports)
    and the stub is told to send there, so no other socket can take a port between choice
    and bind."""
    m = mission
    origin = (m.geodetic_origin.lat_deg, m.geodetic_origin.lon_deg, m.geodetic_origin.alt_m)
    stub_idx = [i for i, v in enumerate(m.vehicles) if v.connection == "stub"]
    expect = [v.sysid for v in m.vehicles]
    for j, i in enumerate(stub_idx):
        expect[i] = j + 1                             # the stub's instance j has sysid j + 1
    key = signing_key(m)
    endpoints = [Endpoint("udpin", "127.0.0.1", 0) if v.connection == "stub" else parse(v.connection)
                 for v in m.vehicles]
    fl = FlightLinks([VehicleLink(v.id, ep, origin, tlog, expect[i], key, link_id=i)
                      for i, (v, ep) in enumerate(zip(m.vehicles, endpoints, strict=True))], signed=key is not None)
    try:
        shared: dict[str, list] = {}           # one transport per connection: several vehicles on one radio or port
        for i, (v, link) in enumerate(zip(m.vehicles, fl.links, strict=True)):
            link.time_scale = speed_factor
            shared.setdefault(v.connection if v.connection != "stub" else f"stub {i}", []).append(link)
        for links in shared.values():
            await links[0].open(links)
        for url in forward_urls:
            fw = Forwarder(url, fl.links)
            await fw.open()
            fl.forwarders.append(fw)
            for link in fl.links:
                link.forwards.append(fw)
        if stub_idx:
            extra = stub_args + (["--signing-key", str(m.flight.signing_key_file)] if key is not None else [])
            if any(m.sim.wind_m_s) and not any(a.startswith("--wind") for a in stub_args):
                extra += [f"--wind={m.sim.wind_m_s[0]:g},{m.sim.wind_m_s[1]:g},0"]     # the mission's weather
            fl.stub = StubProcess([m.vehicles[i].position_m for i in stub_idx], origin, speed_factor, extra,
                                  out_ports=[fl.links[i].local_port for i in stub_idx])
            await fl.stub.start()
    except BaseException:
        fl.close()
        raise
    return fl
