"""The command line: defaults that work, and bad input refused with a clear message."""

import numpy as np
import pytest

import skyjax
from skyjax._cli import main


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
