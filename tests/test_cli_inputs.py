"""The command line against bad and unusual inputs: a table of inputs, each with the one-line
message it must get, its exit code, no traceback, and no file left behind.

Every case of the table is refused before any computation, so the table runs in-process
(``skyjax._cli.main``, which is what the console script calls) in well under a second per case;
a few subprocesses check what only a real process shows (Ctrl-C, the console's stderr).
"""

import errno
import json
import os
import signal
import subprocess
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import skyjax
import skyjax._cli as cli
from skyjax._cli import main

# ---------------------------------------------------------------------------------------------
# Inputs written into the "inputs" folder before a case runs (name -> how to make it).


def _write_inputs(folder):
    folder.mkdir()
    (folder / "bad.json").write_text("{not json")
    (folder / "list.json").write_text("[1, 2]")
    (folder / "orders0.json").write_text('{"config": {"orders": 0}}')
    (folder / "dtype16.json").write_text(json.dumps({"config": {"shell_count": 8}, "dtype": "float16"}))
    (folder / "a_folder.exr").mkdir()
    (folder / "a_folder.json").mkdir()
    (folder / "a_file").write_text("x")
    (folder / "photo.jpg").write_bytes(b"\xff\xd8\xff\xe0" + bytes(64))
    (folder / "broken.exr").write_bytes(b"v/1\x01" + bytes(100))
    skyjax.write_png(folder / "display.png", np.full((8, 16, 3), 128, np.uint8))
    skyjax.write_png(folder / "mask4.png", np.ones((4, 4, 3), np.uint8))
    skyjax.write_png(folder / "mask_none.png", np.zeros((8, 16, 3), np.uint8))
    skyjax.write_exr(folder / "sky.exr", np.full((8, 16, 3), 0.5, np.float32))
    skyjax.write_exr(folder / "zeros.exr", np.zeros((8, 16, 3), np.float32))


FIT = ["fit", "inputs/sky.exr", "--sun-elevation", "20", "--sun-azimuth", "0"]

# (argv, fragment of the one-line message, exit code)
CASES = [
    # render: numbers and ranges
    (["render", "--sun-elevation", "100"], "--sun-elevation must be in [-90.0, 90.0], got 100", 2),
    (["render", "--sun-elevation", "abc"], "--sun-elevation must be a number in [-90.0, 90.0]", 2),
    (["render", "--sun-azimuth", "400"], "--sun-azimuth must be in [-360.0, 360.0]", 2),
    (["render", "--altitude=-5"], "--altitude must be in [0.0, 100000000.0]", 2),
    (["render", "--altitude", "nan"], "--altitude must be in", 2),
    (["render", "--aerosol-density", "inf"], "--aerosol-density must be in [0.0, 1000.0]", 2),
    (["render", "--width", "0"], "--width must be in [1, 16384]", 2),
    (["render", "--height", "0"], "--height must be in [1, 8192]", 2),
    (["render", "--width", "1.5"], "--width must be a number in [1, 16384]", 2),
    (["render", "--wavelengths", "blue"], "--wavelengths must be 'rgb', 'spectral:N' or a comma list", 2),
    (["render", "--wavelengths", "spectral:1"], "--wavelengths spectral:N needs N in [2, 200]", 2),
    (["render", "--wavelengths", "spectral:500"], "--wavelengths spectral:N needs N in [2, 200]", 2),
    (["render", "--wavelengths", "300,550"], "wavelengths in [360, 830] nm", 2),
    (["render", "--projection", "cube"], "argument --projection: invalid choice: 'cube'", 2),
    (["render", "--method", "raytrace"], "argument --method: invalid choice", 2),
    (["render", "--map-size", "1x10"], "--map-size must be ROWSxCOLS with ROWS in [2, 4096]", 2),
    (["render", "--shells", "1"], "--shells must be in [2, 10000]", 2),
    (["render", "--ozone=-3"], "--ozone must be 'on', 'off' or a column in [0, 1000] DU", 2),
    (["render", "--ozone", "lots"], "--ozone must be 'on', 'off' or a column in [0, 1000] DU", 2),
    (["render", "--aod=-0.1"], "--aod must be in [0.0, 10.0]", 2),
    (["render", "--angstrom-exponent", "9"], "--angstrom-exponent must be in [-1.0, 4.0]", 2),
    (["render", "--single-scattering-albedo", "0"], "--single-scattering-albedo must be in (0.0, 1.0]", 2),
    (["render", "--exposure", "0"], "--exposure must be in (0.0, 1000000000000.0]", 2),
    (["render", "--memory-budget", "0"], "--memory-budget must be in [0.1, 10000.0]", 2),
    (["render", "--dtype", "float16"], "argument --dtype: invalid choice", 2),
    (["render", "--colour", "red"], "unrecognized arguments: --colour red", 2),
    (["paint"], "argument COMMAND: invalid choice: 'paint'", 2),
    # render: configuration
    (["render", "--preset", "ultra"], "argument --preset: invalid choice: 'ultra'", 2),
    (["render", "--preset", "draft", "--config", "inputs/bad.json"], "not allowed with argument --preset", 2),
    (["render", "--scattering", "magic"], "argument --scattering: invalid choice", 2),
    (["render", "--scattering", "single", "--multiple-scattering", "none"], "not allowed with argument", 2),
    (["render", "--orders", "3"], "--orders sets orders, which DiscreteOrdinates does not have", 2),
    (["render", "--scattering", "single", "--n-omega", "8"], "--n-omega sets n_omega, which SingleScattering does not", 2),
    (["render", "--scattering", "exact", "--orders", "1"], "ExactOrders.orders must be an integer >= 2, got 1", 2),
    (["render", "--scattering-option", "orders"], "--scattering-option must be FIELD=VALUE", 2),
    (["render", "--scattering-option", "nope=3"], "--scattering-option nope sets nope, which DiscreteOrdinates", 2),
    (["render", "--scattering", "exact", "--scattering-option", 'direction_set="spiral"'],
     "ExactOrders.direction_set must be one of", 2),
    (["render", "--config", "inputs/missing.json"], "--config inputs/missing.json: No such file or directory", 2),
    (["render", "--config", "inputs/bad.json"], "--config inputs/bad.json: Expecting property name", 2),
    (["render", "--config", "inputs/list.json"], "the file holds no configuration object", 2),
    (["render", "--config", "inputs/orders0.json"], "ExactOrders.orders must be an integer >= 2", 2),
    (["render", "--config", "inputs/dtype16.json"], "dtype must be 'float32' or 'float64', got 'float16'", 2),
    # render: the output
    (["render", "-o", "sky.png"], "--output must end in .exr, got 'sky.png'", 2),
    (["render", "-o", "inputs/a_folder.exr"], "--output inputs/a_folder.exr is a folder; give a file name", 2),
    (["render", "-o", "inputs/a_file/sky.exr"], "is a file, not a folder", 2),
    # batch
    (["batch", "-o", "inputs/a_file"], "--output inputs/a_file is a file; batch writes a folder", 2),
    (["batch", "--sun-elevation", "0:10"], "--sun-elevation must be VALUE or START:STOP:COUNT", 2),
    (["batch", "--sun-elevation", "0:10:0"], "--sun-elevation START:STOP:COUNT needs COUNT in [1, 100000]", 2),
    (["batch", "--sun-azimuth", "0:400:3"], "--sun-azimuth must be in [-360.0, 360.0], got 400", 2),
    (["batch", "--batch-size", "0"], "--batch-size must be in [1, 4096]", 2),
    # fit
    (["fit", "inputs/none.exr", "--sun-elevation", "20", "--sun-azimuth", "0"], "IMAGE not found: inputs/none.exr", 2),
    (["fit", "inputs/display.png", "--sun-elevation", "20", "--sun-azimuth", "0"],
     "is an 8-bit PNG, display-referred (tone-mapped, gamma-encoded): give --linearize srgb", 2),
    (["fit", "inputs/photo.jpg", "--sun-elevation", "20", "--sun-azimuth", "0"], "is a display-referred image", 2),
    (["fit", "inputs/broken.exr", "--sun-elevation", "20", "--sun-azimuth", "0"], "cannot read IMAGE inputs/broken.exr", 2),
    (["fit", "inputs/sky.exr", "--sun-azimuth", "0"], "the following arguments are required: --sun-elevation", 2),
    (FIT + ["--camera", "pinhole:200,0,0,0"], "--camera pinhole:FOV,YAW,PITCH,ROLL needs FOV in (0, 180)", 2),
    (FIT + ["--fit", "aerosol"], "--fit must be a comma list of aerosol_density", 2),
    (FIT + ["--sun-exclusion=-1"], "--sun-exclusion must be in [0.0, 90.0]", 2),
    (FIT + ["--mie-g", "1"], "--mie-g must be in [-0.99, 0.99]", 2),
    (FIT + ["--huber", "0"], "--huber must be in (0.0, 1000000.0]", 2),
    (FIT + ["--linearize", "gamma"], "argument --linearize: invalid choice", 2),
    (FIT + ["-o", "fit.txt"], "--output must end in .json, got 'fit.txt'", 2),
    (FIT + ["-o", "inputs/a_folder.json"], "--output inputs/a_folder.json is a folder", 2),
    (FIT + ["--mask", "inputs/mask4.png"], "--mask is 4 x 4 pixels but IMAGE is 16 x 8", 2),
    (FIT + ["--mask", "inputs/none.png"], "--mask not found: inputs/none.png", 2),
    (FIT + ["--mask", "inputs/mask_none.png"], "no valid pixel to fit", 2),
    (["fit", "inputs/zeros.exr", "--sun-elevation", "20", "--sun-azimuth", "0"], "no valid pixel to fit", 2),
    # plan
    (["plan", "--target", "0"], "--target must be in (0.0, 1.0], got 0", 2),
    (["plan", "--sun-elevation", "10:0"], "--sun-elevation LOW:HIGH needs LOW <= HIGH", 2),
    (["plan", "--metric", "mean"], "argument --metric: invalid choice", 2),
    (["plan", "--write", "inputs/a_folder.json"], "--write inputs/a_folder.json is a folder", 2),
]


def _snapshot(folder):
    """Every path under ``folder``, with each file's size and modification time (a folder's own
    time changes when the writability probe makes and removes its temporary file)."""
    return {str(p.relative_to(folder)): (p.stat().st_size, p.stat().st_mtime_ns) if p.is_file() else "folder"
            for p in folder.rglob("*")}


def _run(argv, capsys):
    """(exit code, stdout, stderr) of ``skyjax ARGV`` in this process."""
    try:
        code = main(argv)
    except SystemExit as exit_info:
        code = exit_info.code
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture
def workdir(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv(cli.MEMORY_ENV, raising=False)
    _write_inputs(tmp_path / "inputs")
    return tmp_path


def _assert_refused(workdir, capsys, argv, fragment, code):
    before = _snapshot(workdir)
    got, out, err = _run(argv, capsys)
    lines = [line for line in err.splitlines() if line.strip()]
    assert got == code, (argv, got, err)
    assert len(lines) == 1 and fragment in lines[0], (argv, err)
    assert lines[0].startswith("skyjax"), lines  # says which command answered
    assert "Traceback" not in err and out == ""
    assert _snapshot(workdir) == before  # no file made, changed or left behind


@pytest.mark.parametrize("argv, fragment, code", CASES, ids=[" ".join(c[0])[:60] for c in CASES])
def test_bad_input_is_refused_in_one_line_before_any_work(workdir, capsys, argv, fragment, code):
    _assert_refused(workdir, capsys, argv, fragment, code)


def test_memory_budget_from_the_environment_is_checked(workdir, capsys, monkeypatch):
    monkeypatch.setenv(cli.MEMORY_ENV, "lots")
    _assert_refused(workdir, capsys, ["render"], "$SKYJAX_MEMORY_BUDGET_GB: --memory-budget must be a number", 2)


def test_output_folder_that_cannot_be_written(workdir, capsys):
    if os.geteuid() != 0:
        locked = workdir / "locked"
        locked.mkdir(mode=0o555)
        target = "locked/sub/sky.exr"
    elif os.path.isdir("/sys") and not os.access("/sys", os.W_OK | os.X_OK) or _sys_refuses_files():
        target = "/sys/skyjax-test/sky.exr"  # sysfs refuses new files, even to root
    else:
        pytest.skip("no folder here refuses writes (running as root without sysfs)")
    _assert_refused(workdir, capsys, ["render", "-o", target], "cannot write in the folder", 2)
    _assert_refused(workdir, capsys, ["batch", "-o", os.path.dirname(target)], "cannot write in the folder", 2)


def _sys_refuses_files():
    try:
        with open("/sys/.skyjax-probe", "w"):
            pass
    except OSError:
        return True
    os.remove("/sys/.skyjax-probe")
    return False


def test_a_full_disk_is_refused_before_computing(workdir, capsys, monkeypatch):
    usage = type("Usage", (), {"free": 1000, "total": 10**9, "used": 10**9})
    monkeypatch.setattr(cli.shutil, "disk_usage", lambda path: usage)
    _assert_refused(workdir, capsys, ["render", "--wavelengths", "spectral:41"],
                    "--output: the disk of", 2)
    _assert_refused(workdir, capsys, ["batch"], "has 0.0 MB free, the output needs about", 2)


def test_a_batch_made_with_other_settings_or_a_damaged_manifest(workdir, capsys):
    skies = workdir / "skies"
    skies.mkdir()
    (skies / "manifest.json").write_text(json.dumps({"settings": {"width": 3}, "skies": []}))
    _assert_refused(workdir, capsys, ["batch", "-o", "skies"], "holds a batch made with other settings", 2)
    (skies / "manifest.json").write_text("{")
    _assert_refused(workdir, capsys, ["batch", "-o", "skies"], "cannot read skies/manifest.json", 2)


# ---------------------------------------------------------------------------------------------
# Failures during the work.


def _callback_error():
    """The error a check inside a compiled program raises (``eqx.error_if``): a NaN aerosol
    density under ``jax.jit``."""
    def radiance(aerosol_density):
        atmosphere = skyjax.Atmosphere.earth(aerosol_density=aerosol_density)
        return skyjax.radiance(atmosphere, skyjax.sun_direction(0.0, 30.0), jnp.array([[0.0, 0.0, 1.0]]),
                               skyjax.SkyConfig(scattering=skyjax.SingleScattering(), shell_count=4))

    try:
        jax.jit(radiance)(jnp.float32(np.nan))
    except Exception as error:  # JAX wraps the callback's error
        return error
    raise AssertionError("a NaN aerosol density under jit was not refused")


def test_an_error_inside_a_compiled_program_reads_as_its_check(workdir, capsys, monkeypatch):
    error = _callback_error()
    assert not str(error).startswith("aerosol_density")  # JAX's own text buries it ...
    assert cli._one_line(error) == "aerosol_density must be finite and >= 0"  # ... the command line does not

    def fail(*args, **kwargs):
        raise error

    monkeypatch.setattr(skyjax, "render_image", fail)
    before = _snapshot(workdir)
    code, out, err = _run(["render", "--width", "8", "--height", "4"], capsys)
    assert code == 1 and "Traceback" not in err
    assert err.strip().splitlines()[-1].startswith("skyjax render: error: aerosol_density must be finite and >= 0")
    assert _snapshot(workdir) == before


def _tiny_render(out, *extra):
    return ["render", "--width", "8", "--height", "4", "--shells", "4", "--scattering", "single", "-o", str(out), *extra]


def test_exr_and_png_are_one_unit(workdir, capsys, monkeypatch):
    # A first render writes the pair; a second one that fails at the PNG (a full disk) leaves the
    # first pair as it was and no temporary file.
    assert main(_tiny_render("sky.exr")) == 0
    first = _snapshot(workdir)
    original = skyjax.write_png

    def full_disk(path, image):
        with open(path, "wb") as f:
            f.write(b"\x89PNG")  # a part written ...
        raise OSError(errno.ENOSPC, "No space left on device", str(path))  # ... then the disk is full

    monkeypatch.setattr(skyjax, "write_png", full_disk)
    capsys.readouterr()
    code, _, err = _run(_tiny_render("sky.exr", "--sun-elevation", "40"), capsys)
    assert code == 1 and "No space left on device" in err.strip().splitlines()[-1] and "Traceback" not in err
    assert _snapshot(workdir) == first
    monkeypatch.setattr(skyjax, "write_png", original)
    assert skyjax.read_exr(workdir / "sky.exr")[1]["sun_elevation_deg"] == 20.0


def test_batch_trusts_only_complete_files_and_removes_stale_temporaries(workdir, capsys):
    argv = ["batch", "--sun-elevation", "10:30:2", "--width", "8", "--height", "4", "--shells", "4",
            "--scattering", "single", "--map-size", "4x8", "-o", "skies"]
    assert main(argv) == 0
    skies = workdir / "skies"
    whole = (skies / "sky_00001.exr").read_bytes()
    (skies / "sky_00001.exr").write_bytes(whole[: len(whole) // 2])  # a truncated file
    (skies / ".tmp-abc123.exr").write_bytes(b"left by a killed run")
    capsys.readouterr()
    assert main(argv + ["--contact-sheet"]) == 0
    _, err = capsys.readouterr()
    assert "sky_00001.exr is unreadable" in err and "removed 1 temporary file" in err
    assert "1 already written" in err
    assert not (skies / ".tmp-abc123.exr").exists() and (skies / "contact_sheet.png").is_file()
    channels, _ = skyjax.read_exr(skies / "sky_00001.exr")
    assert channels["RGB"].shape == (4, 8, 3)
    # Rates count this run's skies only: one sky recomputed, not two.
    rate = float(err.split("2/2 skies, ")[1].split(" skies/s")[0])
    assert rate < 1000.0


# ---------------------------------------------------------------------------------------------
# Real processes: what the console shows, and Ctrl-C.


def _env():
    return dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path), JAX_PLATFORMS="cpu")


def test_console_error_is_one_line_without_jax(tmp_path):
    run = subprocess.run([sys.executable, "-m", "skyjax._cli", "render", "--height", "0"], capture_output=True,
                         text=True, cwd=tmp_path, env=_env(), timeout=60)
    assert run.returncode == 2 and run.stdout == ""
    assert run.stderr.strip() == ("skyjax render: error: argument --height: --height must be in [1, 8192], got 0 "
                                  "(see 'skyjax render --help')")
    assert list(tmp_path.iterdir()) == []


def test_ctrl_c_exits_130_without_traceback_or_partial_file(tmp_path):
    env = dict(_env(), SKYJAX_CACHE_DIR="")
    proc = subprocess.Popen([sys.executable, "-m", "skyjax._cli", "render", "--width", "256", "--height", "128",
                             "--wavelengths", "spectral:12", "-o", "sky.exr"], cwd=tmp_path, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = proc.stderr.readline()  # the first progress line comes once the work starts
    assert "compiling and computing" in line, line
    time.sleep(0.5)
    proc.send_signal(signal.SIGINT)
    try:
        out, err = proc.communicate(timeout=120)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise
    assert proc.returncode == 130, (proc.returncode, err)
    assert "Traceback" not in err and "interrupted" in err
    assert [p.name for p in tmp_path.iterdir()] == []


def test_native_log_lines_are_silenced_before_jax_loads(tmp_path):
    # XLA's C++ log lines reach stderr and obey TF_CPP_MIN_LOG_LEVEL (level 0 shows its INFO
    # lines). The command line sets level 3 (only FATAL; the "Very slow compile" banner is an
    # ERROR line) before JAX loads, unless the user set a level: it is read when JAX loads.
    run = "import jax; jax.jit(lambda x: x + 1)(1.0)\n"
    env = {k: v for k, v in _env().items() if k != "TF_CPP_MIN_LOG_LEVEL"}
    shown = subprocess.run([sys.executable, "-c", run], capture_output=True, text=True, timeout=120,
                           env=dict(env, TF_CPP_MIN_LOG_LEVEL="0"))
    if ".cc:" not in shown.stderr:
        pytest.skip("this jaxlib logs nothing at INFO level")
    quiet = subprocess.run([sys.executable, "-c", "import os, sys, skyjax._cli as c\nc._quiet_native_logs()\n"
                            "print(os.environ['TF_CPP_MIN_LOG_LEVEL'], 'jax' in sys.modules)\n"
                            + run], capture_output=True, text=True, timeout=120, env=env)
    assert quiet.stdout.split() == ["3", "False"]  # set, and JAX not loaded yet
    assert ".cc:" not in quiet.stderr and quiet.stderr.strip() == ""


def test_png_linearisation_undoes_srgb_and_drops_clipped_pixels():
    # The sRGB encoding of known linear values, quantised to 8 bits, decodes to within the
    # quantisation step (1/255 in the encoded value: at most 1/255 x the slope 12.92^-1 .. 2.4 of
    # the decoding, < 1 % here); clipped pixels (0 or 255) become NaN, left out of the fit.
    linear = np.array([0.002, 0.02, 0.2, 0.5, 0.9])
    encoded = np.where(linear <= 0.0031308, 12.92 * linear, 1.055 * linear ** (1 / 2.4) - 0.055)
    pixels = np.round(encoded * 255).astype(np.uint8)
    pixels = np.stack([pixels] * 3, axis=-1)[None]  # [1, 5, 3]
    decoded = cli._linear_from_png(pixels, "srgb")[0, :, 0]
    np.testing.assert_allclose(decoded, linear, rtol=0.05, atol=2e-4)
    clipped = cli._linear_from_png(np.array([[[255, 10, 10], [0, 5, 5], [7, 7, 7]]], np.uint8), "linear")
    assert np.isnan(clipped[0, :2]).all() and np.allclose(clipped[0, 2], 7 / 255)
