"""MAVProxy (a real ground station) against the vehicle services.

MAVProxy runs as a subprocess on its ``--master=udpout:`` link.  Its
``--cmd`` commands run before the vehicle is even detected, so ``param set``
of a not-yet-fetched parameter is refused ("Unable to find parameter");
instead the test types commands on MAVProxy's stdin (MAVProxy reads a pipe
line by line) once its output shows that the parameters were received.  The
vehicle runs in a background thread at about twice real time.
"""

import threading
import time

import numpy as np
import pytest

from hale_sitl.mavlink import Parameter, ParameterStore, VehicleServices, VehicleSnapshot, open_link
from hale_sitl.records import StateTruth

from .helpers import Mavproxy, needs_mavproxy

pytestmark = needs_mavproxy


def snapshot_at(time_s):
    t = StateTruth(time_s=time_s, lat_deg=47.0, lon_deg=8.0, alt_m=500.0, vel_ned_m_s=np.array([10.0, 0, 0]),
                   quat_wxyz=np.array([1.0, 0, 0, 0]), omega_b_rad_s=np.zeros(3),
                   accel_b_m_s2=np.array([0, 0, -9.80665]), airspeed_true_m_s=10.0, airspeed_indicated_m_s=9.5)
    return VehicleSnapshot(truth=t, battery_voltage_v=25.0)


class VehicleThread(threading.Thread):
    def __init__(self, max_s=40.0):
        super().__init__(daemon=True)
        self.time_s = 0.0
        self.effects = {}
        self.handled = {}
        self.params = ParameterStore([
            Parameter("TRIM_ARSPD", 10.0, 5.0, 30.0, description="trim airspeed [m/s]",
                      on_change=lambda n, v: self.effects.__setitem__(n, v)),
            Parameter("HB_MODE", 0, 0, 10, is_int=True),
            Parameter("SYSID_THISMAV", 1, 1, 255, is_int=True),
        ])
        self.link = open_link("udpin:127.0.0.1:0")
        self.vehicle = VehicleServices(self.link, self.params, lambda: snapshot_at(self.time_s))
        self.stop = threading.Event()
        self.max_s = max_s

    def run(self):
        deadline = time.monotonic() + self.max_s
        while not self.stop.is_set() and time.monotonic() < deadline:
            self.time_s += 0.01
            for m in self.link.recv(0.005, time_s=self.time_s):
                self.handled[m.get_type()] = self.handled.get(m.get_type(), 0) + 1
                self.vehicle.handle(m, self.time_s)
            self.vehicle.send_due(self.time_s)
        self.link.close()


def test_mavproxy_sees_vehicle_fetches_and_sets_parameter(tmp_path):
    veh = VehicleThread()
    veh.start()
    port = veh.link.local_address[1]
    mav = Mavproxy(f"udpout:127.0.0.1:{port}", tmp_path, "param", cmd="param fetch")
    try:
        mav.wait_for(r"Detected vehicle 1:1")  # HEARTBEAT seen
        mav.wait_for(r"Received 3 parameters")  # PARAM_REQUEST_LIST answered in full
        mav.send("param set TRIM_ARSPD 15")
        deadline = time.monotonic() + 5
        while veh.effects.get("TRIM_ARSPD") != 15.0 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert veh.effects == {"TRIM_ARSPD": 15.0}  # on_change ran: the set took effect
        assert veh.params["TRIM_ARSPD"] == 15.0
        mav.wait_for(r"TRIM_ARSPD\s+15(\.0+)?\b", every="param show TRIM_ARSPD")  # MAVProxy got the echo
        assert veh.handled.get("PARAM_REQUEST_LIST", 0) >= 1 and veh.handled.get("PARAM_SET", 0) >= 1
    finally:
        mav.close()
        veh.stop.set()
        veh.join(timeout=2)
