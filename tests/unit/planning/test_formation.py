import numpy as np
import pytest

from gcs.planning.formation import band_width, formation_offsets, lateral_offsets, swath_width


def test_swath_is_twice_the_spray_radius() -> None:
    assert swath_width(1.5) == 3.0
    with pytest.raises(ValueError, match="spray_radius"):
        swath_width(0.0)


@pytest.mark.parametrize("n", [1, 2, 3, 5, 8])
def test_neighbours_sit_one_swath_apart_and_band_is_n_swaths(n: int) -> None:
    lat = np.sort(lateral_offsets(n, 3.0))
    assert np.allclose(np.diff(lat), 3.0)
    # The band of n swaths is centred on the reference line: edges at ±n·w/2.
    assert lat[0] - 1.5 == pytest.approx(-band_width(n, 3.0) / 2)
    assert lat[-1] + 1.5 == pytest.approx(band_width(n, 3.0) / 2)


def test_leader_is_the_drone_nearest_the_centre() -> None:
    off = formation_offsets(5, 3.0)
    assert off.shape == (5, 2)
    assert off[0].tolist() == [0.0, 0.0]
    assert np.all(off[:, 0] == 0.0)  # line abreast
    assert sorted(np.abs(off[:, 1])) == list(np.abs(off[:, 1]))
    assert abs(formation_offsets(4, 3.0)[0, 1]) == 1.5


def test_formation_needs_a_drone() -> None:
    with pytest.raises(ValueError, match="at least 1 drone"):
        lateral_offsets(0, 3.0)
