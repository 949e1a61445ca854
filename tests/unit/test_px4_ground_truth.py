"""gcs.sim.px4_sitl.GroundTruth, without PX4: true states and heartbeats decoded off a
datagram as PX4 packs them, and kept to an .npz that reads back the same."""

from __future__ import annotations

import socket
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from gcs.sim.px4_sitl import GroundTruth


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_truth_is_decoded_from_a_packed_datagram_and_saved(tmp_path: Path) -> None:
    truth = GroundTruth(port=free_udp_port())
    try:
        mav = mavlink2.MAVLink(None, srcSystem=3, srcComponent=1)
        hb = mav.heartbeat_encode(2, 12, 128 | 1, 0, 4).pack(mav)
        state = mav.hil_state_quaternion_encode(
            0, [1, 0, 0, 0], 0, 0, 0, 336200000, 1146500000, 25500, 120, -40, 5, 0, 0, 0, 0, 0
        ).pack(mav)
        for msg in truth._wanted(hb + state):  # one datagram, as PX4 packs its messages
            truth._take(msg, 1.0)
        assert truth.armed == {3: True}
        s = truth.latest(3)
        assert s is not None
        np.testing.assert_allclose([s.lat, s.lon, s.alt_amsl], [33.62, 114.65, 25.5])
        np.testing.assert_allclose(s.vel_ned, (1.2, -0.4, 0.05))
        path = tmp_path / "truth.npz"
        truth.save(path)
        kept = np.load(path)
        np.testing.assert_allclose(kept["sys3"][0, 1:], [33.62, 114.65, 25.5, 1.2, -0.4, 0.05])
        assert float(kept["wall_minus_mono"]) > 0
    finally:
        truth.close()
