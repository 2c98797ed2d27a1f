"""What one peer can make the vehicle send is bounded and goes to that peer only.

Real loopback sockets; the replies are counted by pymavlink's own parser on
the attacker's and a bystander's sockets (not by our counters).
"""

import os
import socket
import time

import numpy as np

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as M  # noqa: E402

from hale_sitl.mavlink import Parameter, ParameterStore, VehicleServices, VehicleSnapshot, open_link  # noqa: E402
from hale_sitl.mavlink.vehicle import REPLY_BURST, REPLY_RATE_PER_S  # noqa: E402
from hale_sitl.records import StateTruth  # noqa: E402


def snapshot():
    t = StateTruth(time_s=1.0, lat_deg=47.0, lon_deg=8.0, alt_m=500.0, vel_ned_m_s=np.array([10.0, 0, 0]),
                   quat_wxyz=np.array([1.0, 0, 0, 0]), omega_b_rad_s=np.zeros(3),
                   accel_b_m_s2=np.array([0, 0, -9.80665]), airspeed_true_m_s=10.0, airspeed_indicated_m_s=9.5)
    return VehicleSnapshot(truth=t)


class Peer:
    """A raw UDP socket with pymavlink's packer and parser."""

    def __init__(self, port, sysid):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.addr = ("127.0.0.1", port)
        self.mav = M.MAVLink(None, srcSystem=sysid, srcComponent=190)
        self.parser = M.MAVLink(None)
        self.got: dict = {}

    def frame(self, msg) -> bytes:
        return msg.pack(self.mav)

    def send(self, data: bytes):
        self.sock.sendto(data, self.addr)

    def drain(self):
        while True:
            try:
                data = self.sock.recv(65535)
            except BlockingIOError:
                return
            for m in self.parser.parse_buffer(data) or []:
                self.got[m.get_type()] = self.got.get(m.get_type(), 0) + 1


def make_vehicle(n_params=5):
    params = ParameterStore([Parameter(f"P{i}", 0.0, -10, 10) for i in range(n_params)])
    link = open_link("udpin:127.0.0.1:0")
    return link, VehicleServices(link, params, snapshot, rates_hz={k: None for k in range(400)})


def pump(vehicle, peers, wall_s):
    end = time.monotonic() + wall_s
    t = 0.0
    while time.monotonic() < end:
        t += 0.01
        vehicle.update(t, 0.005)
        for p in peers:
            p.drain()


def test_one_datagram_of_thousands_of_list_requests_draws_one_list_to_the_requester_only():
    link, vehicle = make_vehicle(n_params=5)
    port = link.local_address[1]
    attacker, bystander = Peer(port, 66), Peer(port, 255)
    try:
        bystander.send(bystander.frame(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID,
                                                                    0, 0, 0, 3)))
        attacker.send(attacker.frame(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID,
                                                                  0, 0, 0, 3)))
        pump(vehicle, [attacker, bystander], 0.1)
        assert len(link.peers) == 2
        one = attacker.frame(M.MAVLink_param_request_list_message(1, 1))
        datagram = b"".join(attacker.frame(M.MAVLink_param_request_list_message(1, 1)) for _ in range(4000))
        assert len(datagram) < 65507 and datagram.count(one[:3]) >= 4000 - 1
        attacker.send(datagram)
        pump(vehicle, [attacker, bystander], 0.5)
        assert attacker.got.get("PARAM_VALUE", 0) == 5  # one list, in full
        assert bystander.got.get("PARAM_VALUE", 0) == 0  # never sent to anyone else
        # ten more such datagrams within the second: nothing more
        for _ in range(10):
            attacker.send(datagram)
        pump(vehicle, [attacker, bystander], 0.3)
        assert attacker.got.get("PARAM_VALUE", 0) == 5
        assert vehicle.limits.counters.requests_dropped > 0
        # after the interval an honest repeat is answered again, in full
        time.sleep(1.0)
        attacker.send(one)
        pump(vehicle, [attacker, bystander], 0.3)
        assert attacker.got.get("PARAM_VALUE", 0) == 10 and bystander.got.get("PARAM_VALUE", 0) == 0
    finally:
        link.close()


def test_reply_flood_is_bounded_per_second():
    link, vehicle = make_vehicle(n_params=5)
    port = link.local_address[1]
    attacker = Peer(port, 66)
    try:
        read = b"".join(attacker.frame(M.MAVLink_param_request_read_message(1, 1, b"P1", -1)) for _ in range(64))
        ping = b"".join(attacker.frame(M.MAVLink_command_long_message(
            1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0))
            for _ in range(64))
        t0 = time.monotonic()
        for _ in range(40):  # 2560 reads and 2560 requests that each draw an ack and a reply
            attacker.send(read)
            attacker.send(ping)
        pump(vehicle, [attacker], 1.0)
        elapsed = time.monotonic() - t0
        replies = sum(attacker.got.get(k, 0) for k in ("PARAM_VALUE", "COMMAND_ACK", "AUTOPILOT_VERSION"))
        bound = REPLY_BURST + REPLY_RATE_PER_S * elapsed
        assert 0.5 * REPLY_BURST <= replies <= bound + 5, (replies, bound)
        assert vehicle.limits.counters.replies_dropped > 0
    finally:
        link.close()
