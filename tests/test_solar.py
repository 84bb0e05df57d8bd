"""Solar position against an independent computation of the sun's place (Kider et al. 2014 data)."""

import numpy as np
import pytest

import skyjax

# From the capture log distributed with the Kider et al. 2014 sky measurements (Apache-2.0; see
# tests/data/README.md): Cornell, latitude 42.443449, longitude -76.481962, apparent sun zenith and
# azimuth at the start and middle of five scans, computed from time and place by that data set.
CORNELL = (42.443449, -76.481962)
REFERENCE = [
    ("2013-09-24T11:50:00Z", 80.764, 99.347), ("2013-09-24T11:52:41Z", 80.280, 99.814),
    ("2013-09-24T17:10:00Z", 43.238, 184.457), ("2013-09-24T17:11:56Z", 43.269, 185.161),
    ("2013-09-24T17:20:00Z", 43.443, 188.087), ("2013-09-24T17:21:56Z", 43.495, 188.785),
    ("2013-09-24T17:30:00Z", 43.762, 191.683), ("2013-09-24T17:31:56Z", 43.837, 192.372),
]


@pytest.mark.parametrize("time, zenith, azimuth", REFERENCE)
def test_against_the_measurement_log(time, zenith, azimuth):
    # The log's values are given to 1e-3 degree; NOAA's algorithm is good to about 0.01 degree and
    # the refraction models differ most near the horizon (9.7 degrees of elevation here).
    az, el = skyjax.solar_position(time, *CORNELL)
    assert 90.0 - el == pytest.approx(zenith, abs=0.02)
    assert az == pytest.approx(azimuth, abs=0.03)


def test_equinox_noon_and_vectorised_times():
    # On 20 March 2024 (equinox at 03:06 UTC) the sun stands over the equator: at solar noon on the
    # Greenwich meridian (12:07:30 UTC, the equation of time being -7.5 min) it is due south at
    # elevation 90 - latitude (+0.1 degree of declination by then).
    az, el = skyjax.solar_position("2024-03-20T12:07:30", 30.0, 0.0, refraction=False)
    assert el == pytest.approx(60.1, abs=0.1) and az == pytest.approx(180.0, abs=0.3)
    times = np.array(["2013-09-24T11:50:00", "2013-09-24T17:10:00"], dtype="datetime64[s]")
    az, el = skyjax.solar_position(times, *CORNELL)
    assert az.shape == (2,) and el[1] > el[0]
    with pytest.raises(ValueError, match="latitude_deg"):
        skyjax.solar_position("2013-09-24T12:00:00", 95.0, 0.0)
