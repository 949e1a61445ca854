"""``gcs sim`` command line, the simulator in a child process, and its control interface."""

from __future__ import annotations

import argparse
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink

from gcs.cli import sim as cli_sim
from gcs.sim import FaultKind
from gcs.sim.process import SimProcess


def _parse(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="gcs")
    sub = parser.add_subparsers(dest="command", required=True)
    cli_sim.register(sub)
    return parser.parse_args(["sim", *argv])


def test_register_and_arguments_map_to_the_fleet_config():
    args = _parse(
        "--vehicles",
        "3",
        "--home",
        "47.5,8.25",
        "--wind",
        "3,45",
        "--spacing",
        "7",
        "--base-port",
        "15000",
        "--speedup",
        "2",
        "--fault",
        "gps_loss:vehicle=2,at=30,duration=10",
        "--packet-loss",
        "5",
    )
    assert args.func is cli_sim.cmd_sim
    cfg = cli_sim.config_from_args(args)
    assert (cfg.count, cfg.home_lat, cfg.home_lon, cfg.spacing) == (3, 47.5, 8.25, 7.0)
    assert (cfg.base_port, cfg.speedup, cfg.local_base_port) == (15000, 2.0, 14580)
    assert (cfg.wind.speed, cfg.wind.from_deg) == (3.0, 45.0)
    # wind from the north-east blows toward the south-west
    e, n, _ = cfg.wind.mean_enu()
    assert e < 0 and n < 0
    kinds = [(f.kind, f.vehicle, f.at, f.duration, f.value) for f in cfg.faults]
    assert (FaultKind.GPS_LOSS, 2, 30.0, 10.0, None) in kinds
    assert (FaultKind.PACKET_LOSS, None, 0.0, None, 5.0) in kinds
    lat1, lon1 = cfg.home_of(1)
    assert lat1 == pytest.approx(47.5, abs=1e-7) and lon1 > 8.25
    assert not cfg.report_tank  # as PX4: no tank level unless asked for
    # the brief's spelling works too
    args = _parse("--count", "2", "--lat", "10", "--lon", "20", "--local-base-port", "0")
    cfg = cli_sim.config_from_args(args)
    assert (cfg.count, cfg.home_lat, cfg.home_lon, cfg.local_base_port) == (2, 10.0, 20.0, None)
    assert cli_sim.config_from_args(_parse("--report-tank")).report_tank


@pytest.mark.parametrize(
    "argv",
    [["--home", "91,0"], ["--wind", "fast"], ["--fault", "meteor"], ["--fault", "gps_loss:when=3"]],
)
def test_bad_arguments_are_rejected_with_a_message(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        _parse(*argv)
    assert exc.value.code == 2
    assert "error" in capsys.readouterr().err


def test_cmd_sim_runs_and_stops_cleanly(free_udp_base, capsys):
    base = free_udp_base(2)
    args = _parse(
        "--vehicles",
        "2",
        "--base-port",
        str(base),
        "--local-base-port",
        "0",
        "--duration",
        "0.5",
        "--boot",
        "fast",
    )
    assert cli_sim.cmd_sim(args) == 0
    out = capsys.readouterr().out
    assert f"sends to 127.0.0.1:{base}" in out and f"udpin://127.0.0.1:{base + 1}" in out
    assert "stopped" in out


def test_child_process_with_control_interface(free_udp_base, gcs_link):
    base = free_udp_base(2)
    with SimProcess(
        [
            "--vehicles",
            "2",
            "--base-port",
            str(base),
            "--local-base-port",
            "0",
            "--boot",
            "fast",
            "--control-port",
            "0",
            "--report-tank",  # the tank fault and refill below are read from TANK_L
        ]
    ) as sim:
        eps = sim.endpoints
        assert [e["sys_id"] for e in eps] == [1, 2]
        assert eps[1]["mavsdk_url"] == f"udpin://127.0.0.1:{base + 1}"
        link = gcs_link(base + 1)
        link.target = 2
        hb = link.heartbeat()
        assert hb.get_srcSystem() == 2
        with sim.control() as ctl:
            status = ctl.call("status")
            assert [v["sys_id"] for v in status["vehicles"]] == [1, 2]
            ctl.call("fault", spec="link_drop:vehicle=1,duration=4")
            time.sleep(0.3)  # let datagrams already in flight arrive
            mark = link.mark()
            time.sleep(1.0)  # well inside the 4 s outage (margin for a loaded machine)
            assert not link.collect("HEARTBEAT", mark) and not link.collect("ATTITUDE", mark)
            link.wait("ATTITUDE", since=mark, timeout=6)
            ctl.call("fault", kind="empty_tank", vehicle=1)
            link.wait(
                "NAMED_VALUE_FLOAT", lambda m: m.name == "TANK_L" and m.value == 0.0, timeout=3
            )
            ctl.call("refill", vehicle=1, tank_l=4.0)
            link.wait(
                "NAMED_VALUE_FLOAT", lambda m: m.name == "TANK_L" and m.value == 4.0, timeout=3
            )
            with pytest.raises(RuntimeError):
                ctl.call("fault", spec="nonsense")
            assert ctl.call("ping")["ok"]
        assert link.command(31999, target=2).result == mavlink.MAV_RESULT_UNSUPPORTED
        assert sim.stop() == 0, "Ctrl-C (SIGINT) stops it cleanly"
