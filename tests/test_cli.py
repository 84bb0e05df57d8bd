"""The command line: defaults that work, and bad input refused with a clear message."""

import dataclasses
import json
import os
import subprocess
import sys

import jax
import numpy as np
import pytest

import skyjax
from skyjax._cli import METHOD_OPTIONS, PRESET_NAMES, SCATTERING_METHODS, CommandLineError, _base_config, build_parser, main


# 28 s (the default 256 x 512 map, 40 shells): slow. The render path, EXR and PNG output are kept in
# the default run by the smaller renders below.
@pytest.mark.slow
def test_render_with_no_options_writes_exr_and_png(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["render"]) == 0
    assert (tmp_path / "sky.exr").is_file() and (tmp_path / "sky.png").is_file()
    channels, header = skyjax.read_exr(tmp_path / "sky.exr")
    rgb = channels["RGB"]
    assert rgb.shape == (256, 512, 3) and np.all(np.isfinite(rgb))
    assert header["sun_elevation_deg"] == 20.0 and header["config"]["shell_count"] == 40
    zenith = rgb[0].mean(axis=0)
    assert zenith[2] > zenith[0]  # a blue sky
    assert "wrote sky.exr" in capsys.readouterr().out


# 16 s: slow. The default run keeps render from a plan file and at float64 (below); the library's
# fisheye projection in test_image and its spectral colour in test_colour.
@pytest.mark.slow
def test_render_fisheye_spectral(tmp_path):
    out = tmp_path / "f.exr"
    assert main(["render", "--projection", "fisheye", "--height", "24", "--wavelengths", "spectral:8",
                 "--sun-elevation", "-3", "--altitude", "2000", "-o", str(out)]) == 0
    channels, header = skyjax.read_exr(out)
    assert channels["spectral"].shape == (24, 24, 8) and header["projection"] == "fisheye"
    assert (tmp_path / "f.png").is_file()


@pytest.mark.parametrize(
    "argv, words",
    [
        (["--sun-elevation", "100"], ["--sun-elevation", "[-90.0, 90.0]"]),
        (["--sun-elevation", "abc"], ["--sun-elevation"]),
        (["--aerosol-density", "-1"], ["--aerosol-density", "[0.0, 1000.0]"]),
        (["--width", "0"], ["--width", "[1, 16384]"]),
        (["--wavelengths", "blue"], ["--wavelengths"]),
        (["--projection", "cube"], ["--projection"]),
        (["--altitude", "nan"], ["--altitude"]),
    ],
)
def test_bad_input_is_refused_naming_the_option(tmp_path, monkeypatch, capsys, argv, words):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exit_info:
        main(["render", *argv])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    for word in words:
        assert word in err
    assert not (tmp_path / "sky.exr").exists()


def test_output_must_be_exr(tmp_path, capsys):
    assert main(["render", "-o", str(tmp_path / "x.png")]) == 2
    assert "--output" in capsys.readouterr().err


def _sky_exr(path, aerosol_density, exposure):
    """A tiny equirectangular sky as the CLI's fit models it (RGB wavelengths, 12 shells, single
    scattering to keep the test's compilation short, linear sRGB), times an exposure unknown to the fit."""
    atm = skyjax.Atmosphere.earth(aerosol_density=aerosol_density)
    config = skyjax.SkyConfig(scattering=skyjax.SingleScattering(), shell_count=12)
    sun = skyjax.sun_direction(120.0, 25.0)
    image = skyjax.render_image(atm, sun, config, width=32, height=16, units="absolute")
    rgb = np.asarray(image.radiance) @ skyjax.spectrum_to_linear_srgb_matrix(atm.wavelengths_nm)
    skyjax.write_exr(path, rgb * exposure)


def test_fit_recovers_aerosol_density_from_an_image(tmp_path, capsys):
    image = tmp_path / "sky.exr"
    _sky_exr(image, aerosol_density=2.5, exposure=7.0)
    mask = np.zeros((16, 32, 3), np.uint8)
    mask[:8] = 255  # the sky half; the (black) ground below is left out
    skyjax.write_png(tmp_path / "mask.png", mask)
    out = tmp_path / "fit.json"
    code = main(["fit", str(image), "--camera", "equirect", "--sun-elevation", "25", "--sun-azimuth", "120",
                 "--mask", str(tmp_path / "mask.png"), "--fit", "aerosol_density", "--shells", "12",
                 "--multiple-scattering", "none",
                 "--sun-exclusion", "0", "-o", str(out)])
    assert code == 0
    printed = capsys.readouterr().out
    assert "aerosol_density" in printed and "converged" in printed
    result = json.loads(out.read_text())["result"]
    # Noise-free data of the same model: only the solver's tolerance and float32 limit the match.
    assert result["values"]["aerosol_density"] == pytest.approx(2.5, rel=1e-3)
    assert result["converged"] and result["num_samples"] == 8 * 32 * 3
    residual, _ = skyjax.read_exr(tmp_path / "fit_residual.exr")
    assert residual["RGB"].shape == (16, 32, 3) and np.all(residual["RGB"][8:] == 0)
    assert skyjax.read_png(tmp_path / "fit_residual.png").shape == (16, 32, 3)
    # Without --mask the default is the sky above the horizon: the same 8 rows (the same compiled
    # program, so no new compilation).
    assert main(["fit", str(image), "--sun-elevation", "25", "--sun-azimuth", "120", "--fit", "aerosol_density",
                 "--shells", "12", "--scattering", "single", "--sun-exclusion", "0", "-o", str(tmp_path / "f2.json")]) == 0
    again = json.loads((tmp_path / "f2.json").read_text())["result"]
    assert again["num_samples"] == 8 * 32 * 3 and again["values"] == result["values"]


@pytest.mark.parametrize(
    "argv, words",
    [
        (["--camera", "pinhole:200,0,0,0"], ["--camera", "(0, 180)"]),
        (["--camera", "cube"], ["--camera", "equirect"]),
        (["--fit", "aerosol"], ["--fit", "aerosol_density"]),
        (["--sun-exclusion", "-1"], ["--sun-exclusion", "[0.0, 90.0]"]),
    ],
)
def test_fit_bad_options_are_refused_by_name(tmp_path, capsys, argv, words):
    with pytest.raises(SystemExit) as exit_info:
        main(["fit", str(tmp_path / "none.exr"), "--sun-elevation", "20", "--sun-azimuth", "0", *argv])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert all(word in err for word in words)


def test_fit_missing_image_and_mismatched_mask(tmp_path, capsys):
    assert main(["fit", str(tmp_path / "none.exr"), "--sun-elevation", "20", "--sun-azimuth", "0"]) == 2
    assert "IMAGE not found" in capsys.readouterr().err
    _sky_exr(tmp_path / "sky.exr", 1.0, 1.0)
    skyjax.write_png(tmp_path / "mask.png", np.ones((4, 4, 3), np.uint8))
    assert main(["fit", str(tmp_path / "sky.exr"), "--sun-elevation", "20", "--sun-azimuth", "0",
                 "--mask", str(tmp_path / "mask.png"), "-o", str(tmp_path / "f.json")]) == 2
    assert "--mask is 4 x 4" in capsys.readouterr().err
    assert not (tmp_path / "f.json").exists()


def test_help_starts_without_jax():
    # `skyjax --help` and argument errors come before JAX is imported (it takes seconds to load).
    code = ("import sys, skyjax._cli\n"
            "try:\n    skyjax._cli.main(['--help'])\nexcept SystemExit:\n    pass\n"
            "print('jax' in sys.modules)")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert "usage: skyjax" in run.stdout and run.stdout.strip().endswith("False"), run.stdout


def test_compilation_cache_stores_programs_for_the_next_process(tmp_path):
    # A program compiled in one process is written to the cache folder, and a second process with
    # the same program reads it instead of compiling (JAX logs the cache hit).
    code = ("import skyjax, jax, jax.numpy as jnp\n"
            "events = []\n"
            "jax.monitoring.register_event_listener(lambda name, **kw: events.append(name))\n"
            "print(skyjax.enable_compilation_cache(min_compile_time_s=0.0))\n"
            "print(float(jax.jit(lambda x: jnp.sin(x) * 3.0)(jnp.float32(2.0))))\n"
            "print('/jax/compilation_cache/cache_hits' in events)\n")
    env = dict(os.environ, SKYJAX_CACHE_DIR=str(tmp_path / "cache"), JAX_PLATFORMS="cpu")
    first = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env)
    assert first.stdout.splitlines()[0] == str(tmp_path / "cache")
    assert any((tmp_path / "cache").iterdir())
    assert first.stdout.splitlines()[2] == "False"  # compiled, not loaded
    second = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env)
    assert second.stdout.splitlines()[1:] == [first.stdout.splitlines()[1], "True"]  # same value, loaded
    off = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env=dict(env, SKYJAX_CACHE_DIR=""))
    assert off.stdout.splitlines()[0] == "None" and off.stdout.splitlines()[2] == "False"


def test_plan_with_its_defaults_writes_a_config_that_render_reads(tmp_path, capsys):
    # The default target (95th percentile within 10 % over the sky, sun 10-90 deg) has a plan, and
    # what --write writes is one flag away from a render.
    assert main(["plan", "--write", str(tmp_path / "plan.json")]) == 0
    written = json.loads((tmp_path / "plan.json").read_text())
    assert written["predicted_error"] <= 0.1 and written["metric"] == "p95"
    assert skyjax.SkyConfig.from_dict(written["config"]) == skyjax.candidate_config(written["candidate"])
    assert main(["plan", "--target", "0.5", "--write", str(tmp_path / "cheap.json")]) == 0
    cheap = skyjax.SkyConfig.from_dict(json.loads((tmp_path / "cheap.json").read_text())["config"])
    out = tmp_path / "c.exr"
    assert main(["render", "--config", str(tmp_path / "cheap.json"), "--width", "8", "--height", "4", "-o", str(out)]) == 0
    header = skyjax.read_exr(out)[1]
    used = skyjax.SkyConfig.from_dict(header["config"])
    # The render sets the map and, from the memory budget, the rays per chunk (which do not change the sky).
    assert used.ray_batch_size <= cheap.ray_batch_size
    assert used == cheap.replace(map_shape=(64, 128), elevation_range_deg=(-90.0, 90.0), ray_batch_size=used.ray_batch_size)


def test_presets_and_bad_config_files(tmp_path, capsys):
    assert PRESET_NAMES == tuple(skyjax.PRESETS)
    out = tmp_path / "d.exr"
    assert main(["render", "--preset", "draft", "--shells", "6", "--width", "8", "--height", "4", "-o", str(out)]) == 0
    config = skyjax.SkyConfig.from_dict(skyjax.read_exr(out)[1]["config"])
    assert config.shell_count == 6 and config.scattering == skyjax.SingleScattering()
    capsys.readouterr()
    bad = tmp_path / "bad.json"
    for text, words in [('{"config": {"orders": 0}}', "ExactOrders.orders must be an integer >= 2"),
                        ("[1, 2]", "no configuration"), ("{not json", "Expecting property name")]:
        bad.write_text(text)
        assert main(["render", "--config", str(bad), "-o", str(tmp_path / "x.exr")]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert err[-1].startswith("skyjax render: error: --config") and words in err[-1], err
        assert not (tmp_path / "x.exr").exists()
    assert main(["render", "--config", str(tmp_path / "missing.json")]) == 2
    assert "No such file" in capsys.readouterr().err


def _parsed_config(argv, shells=40, method=skyjax.DiscreteOrdinates()):
    return _base_config(build_parser().parse_args(argv), shells, method)


def test_every_method_and_its_options_are_reachable():
    config, dtype = _parsed_config(["render", "--scattering", "exact", "--orders", "3", "--n-omega", "8",
                                    "--phase-normalization", "--method-shells", "6",
                                    "--scattering-option", "table_shape=[8,8,8,4]",
                                    "--scattering-option", 'direction_set="gauss"'])
    assert config.scattering == skyjax.ExactOrders(orders=3, n_omega=8, phase_normalization=True, shells=6,
                                                   table_shape=(8, 8, 8, 4), direction_set="gauss")
    assert _parsed_config(["render", "--scattering", "exact", "--orders", "4", "--scattering-option", 'tail="geometric"'])[
        0].scattering == skyjax.ExactOrders(orders=4, tail="geometric")
    with pytest.raises(CommandLineError, match="needs orders >= 4"):
        _parsed_config(["render", "--scattering", "exact", "--orders", "3", "--scattering-option", 'tail="geometric"'])
    assert dtype == "float32" and config.shell_count == 40
    assert _parsed_config(["render", "--scattering", "single"])[0].scattering == skyjax.SingleScattering()
    assert _parsed_config(["render"])[0].scattering == skyjax.DiscreteOrdinates()  # render's and batch's default
    assert _parsed_config(["render", "--scattering", "isotropic", "--method-shells", "5"])[0].scattering == \
        skyjax.IsotropicMultiple(shells=5)
    assert _parsed_config(["fit", "x.exr", "--sun-elevation", "10", "--sun-azimuth", "0", "--method-shells", "5"], 24,
                          skyjax.IsotropicMultiple())[0].scattering == skyjax.IsotropicMultiple(shells=5)
    # A preset's method is kept and changed, not replaced by the default one.
    high = skyjax.SkyConfig.preset("high")
    assert _parsed_config(["render", "--preset", "high", "--orders", "3"])[0].scattering == \
        dataclasses.replace(high.scattering, orders=3)
    assert _parsed_config(["render", "--scattering", "ordinates", "--scattering-option", "streams=16"])[0].scattering == \
        skyjax.DiscreteOrdinates(streams=16)
    # The names point at the library's methods, and every method option at a field of one.
    fields = set()
    for name in SCATTERING_METHODS.values():
        assert issubclass(getattr(skyjax, name), skyjax.ScatteringMethod)
        fields |= {f.name for f in dataclasses.fields(getattr(skyjax, name))}
    assert {field for _, _, field, _, _ in METHOD_OPTIONS} <= fields


def test_float64_of_a_plan_file_is_applied(tmp_path, monkeypatch, capsys):
    plan = tmp_path / "plan.json"
    config = skyjax.SkyConfig(scattering=skyjax.SingleScattering(), shell_count=4)
    plan.write_text(json.dumps({"config": config.to_dict(), "dtype": "float64"}))
    seen = []
    original = skyjax.render_image

    def recording(atmosphere, *args, **kwargs):
        seen.append(atmosphere.bottom_radius_m.dtype)
        return original(atmosphere, *args, **kwargs)

    monkeypatch.setattr(skyjax, "render_image", recording)
    out = tmp_path / "d.exr"
    assert main(["render", "--config", str(plan), "--width", "8", "--height", "4", "-o", str(out)]) == 0
    assert seen == [np.dtype("float64")] and skyjax.read_exr(out)[1]["dtype"] == "float64"
    assert not jax.config.jax_enable_x64  # only for the command


# 12 s: slow. The default run keeps ozone's effect on the twilight sky (test_ozone) and the command
# line's atmosphere options (test_aerosol_in_optical_depth_terms_reaches_the_atmosphere).
@pytest.mark.slow
def test_ozone_keeps_the_twilight_zenith_blue(tmp_path):
    # Sun 4 degrees below the horizon: the zenith's light crossed the ozone layer on a long slant
    # path, and ozone's Chappuis band absorbs more at 680 nm than at 440 nm (cross sections about
    # 1.3e-21 and 1.2e-22 cm^2 in skyjax._ozone), so 300 DU must raise the zenith's blue/red ratio. The renders differ
    # only in ozone (same program): a 20 % rise is far beyond rounding (measured here 32 %).
    ratios = {}
    for ozone in ("off", "on"):
        out = tmp_path / f"{ozone}.exr"
        assert main(["render", "--sun-elevation=-4", "--width", "8", "--height", "4", "--shells", "12",
                     "--ozone", ozone, "--no-sun-disk", "-o", str(out)]) == 0
        channels, header = skyjax.read_exr(out)
        zenith = channels["spectral"][0].mean(axis=0)  # 440, 550, 680 nm
        ratios[ozone] = zenith[0] / zenith[2]
        assert (header["atmosphere"]["ozone_absorption"] != [0.0, 0.0, 0.0]) == (ozone == "on")
    assert ratios["on"] > 1.2 * ratios["off"], ratios


def test_aerosol_in_optical_depth_terms_reaches_the_atmosphere(tmp_path):
    # --aod, --angstrom-exponent and --single-scattering-albedo set Atmosphere.earth's aod_550,
    # angstrom_exponent and single_scattering_albedo: the header's aerosol optical depth at
    # 550 nm is the one asked for (to float32), it follows lambda^-alpha across the wavelengths,
    # and scattering / extinction is the albedo.
    out = tmp_path / "a.exr"
    assert main(["render", "--width", "8", "--height", "4", "--wavelengths", "440,550,680", "--aod", "0.2",
                 "--angstrom-exponent", "1.3", "--single-scattering-albedo", "0.85", "--scattering", "single",
                 "-o", str(out)]) == 0
    atmosphere = skyjax.Atmosphere.from_dict(skyjax.read_exr(out)[1]["atmosphere"])
    tau = np.asarray(skyjax.aerosol_optical_depth(atmosphere))
    np.testing.assert_allclose(tau, 0.2 * (np.array([440.0, 550.0, 680.0]) / 550.0) ** -1.3, rtol=1e-5)
    np.testing.assert_allclose(np.asarray(atmosphere.mie_scattering) / np.asarray(atmosphere.mie_extinction), 0.85,
                               rtol=1e-6)
