"""The dose layer of the live as-applied map: a steady pass applies exactly the rate its flow
and speed give, a constant pump over-doses where the vehicle slows while the speed-scaled one
(gcs.planning.dose) holds the target within ±10 %, overlaps add up, and a snapshot keeps it."""

from __future__ import annotations

import numpy as np
import pytest
from shapely.geometry import box

from gcs.coverage.live import LiveCoverage
from gcs.planning import dose

R = 1.5  # spray radius [m]
SWATH = 2 * R


def _map(target: float | None = 25.0) -> LiveCoverage:
    return LiveCoverage(
        box(0, 0, 60, 10), spray_radius=R, n_vehicles=2, resolution=0.1, target_rate_l_ha=target
    )


def _pass(cov: LiveCoverage, v: int, speed: np.ndarray, flow: np.ndarray, y: float = 5.0):
    """Feed a pass along y from x = 0 at the given speeds (10 Hz) and flows."""
    dt = 0.1
    x = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * dt)])
    t = dt * np.arange(len(x))
    cov.add_many(v, t, np.column_stack([x, np.full(len(x), y)]), True, flow_l_min=flow)
    return x


def test_a_steady_pass_applies_the_rate_of_its_flow_and_speed() -> None:
    cov = _map()
    q = float(dose.flow_for(25.0, SWATH, 5.0))  # 2.25 l/min
    n = 100
    _pass(cov, 0, np.full(n, 5.0), np.full(n, q))
    d = cov.dose_l_ha
    g = cov.grid
    cols = (g.origin[0] + (np.arange(g.shape[1]) + 0.5) * g.resolution > 2.0) & (
        g.origin[0] + (np.arange(g.shape[1]) + 0.5) * g.resolution < 45.0
    )
    rows = np.abs(g.origin[1] + (np.arange(g.shape[0]) + 0.5) * g.resolution - 5.0) < R - 0.1
    inner = d[np.ix_(rows, cols)]
    assert inner.mean() == pytest.approx(25.0, rel=0.01)
    assert np.allclose(inner, 25.0, rtol=0.02)
    # the total put down is what the pump delivered, and the half disc ahead of the end
    sprayed_l = float(d.sum()) * g.cell_area / dose.M2_PER_HA
    cap_l = 0.5 * np.pi * R**2 * 25.0 / dose.M2_PER_HA
    assert sprayed_l == pytest.approx(q * (n - 1) * 0.1 / 60.0 + cap_l, rel=0.01)
    f = cov.figures().dose
    assert f is not None and f.target_l_ha == 25.0 and f.mean_l_ha == pytest.approx(25, rel=0.05)
    # on target: the whole strip, 3 m × 49.5 m of the 60 m × 10 m field, and the cap ahead
    # of its end (the half disc behind its start gets no dose: sprayed, under-dosed)
    assert f.within_pct == pytest.approx(100 * (3.0 * 49.5 + 0.5 * np.pi * R**2) / 600, abs=0.5)
    assert f.under_pct < 1.5 and f.over_pct == 0.0
    assert cov.figures().to_dict()["dose"]["within_10pct"] == f.within_pct


def test_speed_scaled_flow_holds_the_rate_where_a_constant_pump_over_doses() -> None:
    # a pass that slows from 5 to 2 m/s and speeds up again (a lane end, an obstacle)
    speed = np.concatenate([np.full(40, 5.0), np.linspace(5, 2, 30), np.linspace(2, 5, 30),
                            np.full(40, 5.0)])  # fmt: skip
    fixed = np.full(len(speed), float(dose.flow_for(25.0, SWATH, 5.0)))
    scaled = np.array(
        [dose.pump_fraction(v, 25.0, SWATH, 0.3, 3.3, 1.0) * 3.3 for v in speed], float
    )
    shares = {}
    for name, flow in (("fixed", fixed), ("scaled", scaled)):
        cov = _map()
        x = _pass(cov, 0, speed, flow)
        d = cov.dose_l_ha
        g = cov.grid
        xs = g.origin[0] + (np.arange(g.shape[1]) + 0.5) * g.resolution
        row = int((5.0 - g.origin[1]) / g.resolution)
        along = d[row, (xs > 1.0) & (xs < x[-1] - 1.0)]
        shares[name] = float(np.mean(np.abs(along / 25.0 - 1.0) <= 0.10))
        if name == "fixed":
            assert along.max() > 1.8 * 25.0  # at 2 m/s a constant pump puts down 2.5×
    assert shares["scaled"] > 0.99 and shares["fixed"] < 0.8, shares


def test_overlapping_passes_add_and_count_as_over_dosed() -> None:
    cov = _map()
    q = float(dose.flow_for(25.0, SWATH, 5.0))
    _pass(cov, 0, np.full(100, 5.0), np.full(100, q), y=5.0)
    _pass(cov, 1, np.full(100, 5.0), np.full(100, q), y=6.0)  # 1 m apart: 2 m overlap
    g = cov.grid
    col = int((20.0 - g.origin[0]) / g.resolution)
    row = int((5.5 - g.origin[1]) / g.resolution)
    assert cov.dose_l_ha[row, col] == pytest.approx(50.0, rel=0.02)
    f = cov.dose_figures()
    assert f is not None and f.over_pct > 10.0


def test_no_flow_no_dose_and_no_target_no_dose_figures() -> None:
    cov = _map(target=None)
    _pass(cov, 0, np.full(50, 5.0), np.full(50, np.nan))
    assert float(cov.dose_l_ha.max()) == 0.0 and cov.coverage().sprayed_m2 > 0
    assert cov.figures().dose is None
    with pytest.raises(ValueError, match="target_rate_l_ha"):
        _map(target=-1.0)


def test_a_snapshot_keeps_the_dose_map_and_continues_it_exactly() -> None:
    q = float(dose.flow_for(25.0, SWATH, 5.0))
    whole = _map()
    _pass(whole, 0, np.full(100, 5.0), np.full(100, q))
    part = _map()
    dt = 0.1
    x = 0.5 * dt * 10 * np.arange(100)  # 0.5 m per sample at 5 m/s
    t = dt * np.arange(100)
    xy = np.column_stack([x, np.full(100, 5.0)])
    part.add_many(0, t[:50], xy[:50], True, flow_l_min=q)
    again = LiveCoverage.restore(part.snapshot())
    again.add_many(0, t[50:], xy[50:], True, flow_l_min=q)
    assert np.allclose(again.dose_l_ha, whole.dose_l_ha, atol=1e-3)
    assert again.dose_figures() == whole.dose_figures()


def test_the_dose_png_colours_cells_by_their_share_of_the_target() -> None:
    import io

    from PIL import Image

    from gcs.coverage.export import _DOSE_LUT, dose_png

    cov = _map()
    q = float(dose.flow_for(25.0, SWATH, 5.0))
    _pass(cov, 0, np.full(100, 5.0), np.full(100, q), y=3.0)  # on target
    _pass(cov, 1, np.full(100, 5.0), np.full(100, 2 * q), y=7.5)  # double: > 150 %
    img = np.asarray(Image.open(io.BytesIO(dose_png(cov))))[::-1]  # row 0 = south again
    g = cov.grid

    def px(x: float, y: float) -> tuple[int, ...]:
        return tuple(img[int((y - g.origin[1]) / g.resolution), int((x - g.origin[0]) / 0.1)])

    assert px(20.0, 3.0) == tuple(_DOSE_LUT[3])  # ±10 %
    assert px(20.0, 7.5) == tuple(_DOSE_LUT[5])  # > 150 %
    assert px(55.0, 5.0) == tuple(_DOSE_LUT[0])  # unsprayed
    # coarse: blocks of k × k cells show their mean, same classes in the middle of a strip
    coarse = np.asarray(Image.open(io.BytesIO(dose_png(cov, max_size=150))))[::-1]
    k = -(-g.shape[1] // 150)
    assert coarse.shape[1] == -(-g.shape[1] // k)
    row, col = int((3.0 - g.origin[1]) / (0.1 * k)), int((20.0 - g.origin[0]) / (0.1 * k))
    assert tuple(coarse[row, col]) == tuple(_DOSE_LUT[3])


def test_with_the_ground_speed_the_dose_does_not_depend_on_when_samples_were_taken() -> None:
    # a steady 5 m/s pass whose position arrives at 12.5 Hz, sampled by the service at
    # 10 Hz: each sample holds the latest position, up to 80 ms old
    rng = np.random.default_rng(3)
    t = 0.1 * np.arange(1, 101) + rng.uniform(0.0, 0.01, 100)
    heard = np.floor(t * 12.5) / 12.5
    xy = np.column_stack([5.0 * heard, np.full(len(t), 5.0)])
    q = float(dose.flow_for(25.0, SWATH, 5.0))
    shares = {}
    for name, speed in (("speed", 5.0), ("no speed", None)):
        cov = _map()
        cov.add_many(0, t, xy, True, flow_l_min=q, speed_m_s=speed)
        g = cov.grid
        xs = g.origin[0] + (np.arange(g.shape[1]) + 0.5) * g.resolution
        row = int((5.0 - g.origin[1]) / g.resolution)
        along = cov.dose_l_ha[row, (xs > 1.0) & (xs < xy[-1, 0] - 1.0)]
        shares[name] = float(np.mean(np.abs(along / 25.0 - 1.0) <= 0.10))
    assert shares["speed"] > 0.98 and shares["no speed"] < 0.9, shares
