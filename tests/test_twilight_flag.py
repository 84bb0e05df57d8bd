"""Suns deeper in twilight than a method is validated for are flagged, not returned as if good.

The spherical Monte Carlo's twilight case (the sun 3 degrees below the horizon) is the deepest any
reference covers. Below it the discrete ordinates' diffuse field, plane-parallel at each point and
lit by the sun there, misses the light scattered from distant sunlit air
(``experiments/results/fast_twilight.json``): the first test shows that limit on a small case, the
others that the library and the command line flag such suns, and only those.
"""

import json
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import skyjax
from skyjax._checks import twilight_flag
from skyjax._cli import main

# Cheap versions of the two multiple-scattering methods (the flag is about the method, not its sizes).
SMALL_ORDINATES = skyjax.SkyConfig(scattering=skyjax.DiscreteOrdinates(streams=4, layers=8, sun_rows=16), shell_count=10)
SMALL_ORDERS = skyjax.SkyConfig(scattering=skyjax.ExactOrders(orders=2, n_omega=8, sun_axis="horizon", shells=6),
                                shell_count=10)


def _accuracy_warnings(call):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        value = call()
    return value, [w for w in caught if issubclass(w.category, skyjax.AccuracyWarning)]


def test_the_discrete_ordinates_diffuse_field_goes_black_in_deep_twilight_where_the_orders_do_not():
    # The sun 10 degrees down: every point of a view 30 degrees up (within the 60 km atmosphere) is in
    # the planet's shadow, so its single scattering is 0; the second order still brings the light
    # that air far toward the sun scatters. The discrete ordinates have no diffuse light where no
    # air above a point is lit, and return 0: what the flag is for.
    atmosphere = skyjax.Atmosphere.earth(wavelengths_nm=(440.0,))
    sun = skyjax.sun_direction(0.0, -10.0)
    views = skyjax.direction(jnp.asarray([0.0, np.pi]), jnp.asarray(np.deg2rad([30.0, 30.0])))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", skyjax.AccuracyWarning)
        single = np.asarray(skyjax.radiance(atmosphere, sun, views, SMALL_ORDINATES.replace(scattering=skyjax.SingleScattering())))
        ordinates = np.asarray(skyjax.radiance(atmosphere, sun, views, SMALL_ORDINATES))
        orders = np.asarray(skyjax.radiance(atmosphere, sun, views, SMALL_ORDERS))
    assert np.all(single == 0.0)
    assert np.all(ordinates == 0.0)
    assert np.all(orders > 1e-8)  # about 3e-7 /sr at 440 nm, a tenth of a percent of the daytime sky's


@pytest.mark.parametrize("elevation, flagged", [(10.0, False), (-3.0, False), (-3.2, True), (-8.0, True)])
def test_radiance_flags_the_sun_below_the_validated_twilight(elevation, flagged):
    atmosphere = skyjax.Atmosphere.earth(wavelengths_nm=(550.0,))
    views = skyjax.direction(jnp.asarray([0.0]), jnp.asarray([0.5]))
    value, caught = _accuracy_warnings(
        lambda: skyjax.radiance(atmosphere, skyjax.sun_direction(30.0, elevation), views, SMALL_ORDINATES))
    assert np.all(np.isfinite(np.asarray(value)))  # flagged, still computed
    assert len(caught) == int(flagged)
    if flagged:
        text = str(caught[0].message)
        assert f"{elevation:.1f} deg" in text and "-3 deg" in text and "DiscreteOrdinates" in text
        assert caught[0].filename == __file__  # it points at the caller, not at skyjax


def test_each_method_says_what_it_knows_below_the_validated_twilight():
    sun = skyjax.sun_direction(0.0, -6.0)
    assert "plane-parallel" in twilight_flag(skyjax.DiscreteOrdinates(), sun)
    assert "spherically" in twilight_flag(skyjax.ExactOrders(orders=3), sun)
    assert "no reference" in twilight_flag(skyjax.IsotropicMultiple(), sun)
    # Single scattering has no diffuse field to get wrong: its twilight is the exact first order.
    assert twilight_flag(skyjax.SingleScattering(), sun) is None
    # A batch is flagged by its lowest sun.
    suns = np.stack([skyjax.sun_direction(0.0, e) for e in (20.0, -4.0, 5.0)])
    assert "-4.0 deg" in twilight_flag(skyjax.DiscreteOrdinates(), suns)
    # A traced sun cannot be read: nothing is said, and nothing fails.
    assert jax.jit(lambda s: jnp.float32(twilight_flag(skyjax.DiscreteOrdinates(), s) is None))(sun) == 1.0


def test_batches_fits_and_tables_flag_their_suns():
    atmosphere = skyjax.Atmosphere.earth(wavelengths_nm=(550.0,))
    config = SMALL_ORDINATES.replace(map_shape=(4, 8))
    suns = np.stack([skyjax.sun_direction(0.0, e) for e in (10.0, -5.0)])
    _, caught = _accuracy_warnings(lambda: skyjax.sky_map_batch(atmosphere, suns, config))
    assert len(caught) == 1 and "-5.0 deg" in str(caught[0].message)
    tables = skyjax.sky_tables(atmosphere, config)
    _, caught = _accuracy_warnings(lambda: skyjax.sky_map_from_tables(tables, suns[1]))
    assert len(caught) == 1
    _, caught = _accuracy_warnings(lambda: skyjax.sky_map_from_tables(tables, suns[0]))
    assert not caught


def test_the_command_line_says_it_once_and_writes_it_into_the_file(tmp_path, capsys):
    config = tmp_path / "small.json"
    config.write_text(json.dumps({"config": SMALL_ORDINATES.to_dict()}))
    out = tmp_path / "dusk.exr"
    assert main(["render", "--config", str(config), "--width", "8", "--height", "4", "--sun-elevation", "-5",
                 "-o", str(out)]) == 0
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if "warning" in line.lower()]
    assert len(lines) == 1 and lines[0].startswith("skyjax render: warning: the sun at -5.0 deg")
    assert "Traceback" not in err and "AccuracyWarning" not in err
    header = skyjax.read_exr(out)[1]
    assert "-5.0 deg" in header["accuracy_warning"]
    day = tmp_path / "day.exr"
    assert main(["render", "--config", str(config), "--width", "8", "--height", "4", "--sun-elevation", "5",
                 "-o", str(day)]) == 0
    assert "warning" not in capsys.readouterr().err.lower()
    assert "accuracy_warning" not in skyjax.read_exr(day)[1]

